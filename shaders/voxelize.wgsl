// Crop into the reference box frame, dynamic voxelization and the
// per-voxel mean of all 4 point features (docs/stage1.md §2.2, §2.4, §3).
//
// Points of batch item b live in slots [b·pcap, (b+1)·pcap) in the order of
// their source cloud; `keep[slot]` says whether the slot holds a kept point.
// The voxel mean sums a voxel's points in ascending slot order (a linked
// list built with atomicExchange, walked by smallest-index-first), so the
// features are bitwise identical from run to run.

const NONE: u32 = 0xffffffffu;

// ---- crop --------------------------------------------------------------------

struct CropItem {
    // Box center c (global, rounded to f32).
    cx: f32,
    cy: f32,
    cz: f32,
    // First point of the item's cloud in `cloud`.
    first: u32,
    // Box rotation R (box → global), row-major.
    r: array<f32, 9>,
    // Points of the item's cloud.
    count: u32,
    _pad0: u32,
    _pad1: u32,
}

struct Crop {
    batch: u32,
    pcap: u32,
    // Points in `cloud` (its length / 4).
    cloud_points: u32,
    _pad0: u32,
    lo: vec3<f32>,
    _pad1: u32,
    hi: vec3<f32>,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> c: Crop;
@group(0) @binding(1) var<storage, read_write> cr_counts: array<atomic<u32>>;
@group(0) @binding(1) var<storage, read> cr_cloud: array<f32>;
@group(0) @binding(2) var<storage, read> cr_items: array<CropItem>;
@group(0) @binding(3) var<storage, read_write> cr_pts: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cr_keep: array<u32>;
@group(0) @binding(5) var<storage, read_write> cr_count: array<atomic<u32>>;

// counts[b] = 0 for every item, and the overflow flag counts[batch] = 0.
@compute @workgroup_size(64)
fn crop_reset(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x <= c.batch {
        atomicStore(&cr_counts[gid.x], 0u);
    }
}

// p′ = Rᵀ·(p − c); kept iff lo < p′ < hi on x, y, z (strict). Intensity as is.
@compute @workgroup_size(64)
fn crop(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if i >= c.pcap || b >= c.batch {
        return;
    }
    let item = cr_items[b];
    if i == 0u && (item.count > c.pcap || item.first + item.count > c.cloud_points) {
        atomicOr(&cr_count[c.batch], 1u);
    }
    let slot = b * c.pcap + i;
    var kept = false;
    var q = vec4<f32>(0.0);
    if i < item.count && item.first + i < c.cloud_points {
        let s = (item.first + i) * 4u;
        let d = vec3<f32>(cr_cloud[s] - item.cx, cr_cloud[s + 1u] - item.cy, cr_cloud[s + 2u] - item.cz);
        let r = item.r;
        let v = vec3<f32>(
            r[0] * d.x + r[3] * d.y + r[6] * d.z,
            r[1] * d.x + r[4] * d.y + r[7] * d.z,
            r[2] * d.x + r[5] * d.y + r[8] * d.z,
        );
        kept = all(c.lo < v) && all(v < c.hi);
        q = vec4<f32>(v, cr_cloud[s + 3u]);
    }
    cr_pts[slot] = select(vec4<f32>(0.0), q, kept);
    cr_keep[slot] = select(0u, 1u, kept);
    if kept {
        atomicAdd(&cr_count[b], 1u);
    }
}

@group(0) @binding(1) var<storage, read> ce_count: array<u32>;
@group(0) @binding(2) var<storage, read_write> ce_pts: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> ce_keep: array<u32>;

// An item that kept no point gets the single point (0, 0, 0, 0) in its first slot.
@compute @workgroup_size(64)
fn crop_empty(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if b >= c.batch {
        return;
    }
    if ce_count[b] == 0u {
        ce_pts[b * c.pcap] = vec4<f32>(0.0);
        ce_keep[b * c.pcap] = 1u;
    }
}

// ---- voxelize ----------------------------------------------------------------

struct Vox {
    batch: u32,
    pcap: u32,
    // Spatial shape [D, H, W] of the key.
    d: u32,
    h: u32,
    w: u32,
    // Voxelizer grid (x, y, z).
    nx: u32,
    ny: u32,
    nz: u32,
    lo: vec3<f32>,
    cap: u32,
    size: vec3<f32>,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> v: Vox;
@group(0) @binding(1) var<storage, read> vx_pts: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> vx_keep: array<u32>;
@group(0) @binding(3) var<storage, read_write> vx_bits: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> vx_pkey: array<u32>;

// c = ⌊(p − lo)/size⌋ in f32 with true division; outside [0, n) the point is dropped.
@compute @workgroup_size(64)
fn mark(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if i >= v.pcap || b >= v.batch {
        return;
    }
    let slot = b * v.pcap + i;
    var key = NONE;
    if vx_keep[slot] != 0u {
        let q = vx_pts[slot];
        let f = floor((q.xyz - v.lo) / v.size);
        let n = vec3<f32>(f32(v.nx), f32(v.ny), f32(v.nz));
        if all(f >= vec3<f32>(0.0)) && all(f < n) {
            let ci = vec3<u32>(f);
            key = ((b * v.d + ci.z) * v.h + ci.y) * v.w + ci.x;
            atomicOr(&vx_bits[key >> 5u], 1u << (key & 31u));
        }
    }
    vx_pkey[slot] = key;
}

@group(0) @binding(1) var<storage, read> rs_count: array<u32>;
@group(0) @binding(2) var<storage, read_write> rs_head: array<u32>;

// Empties every voxel's point list.
@compute @workgroup_size(64)
fn reset(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < min(rs_count[0], v.cap) {
        rs_head[gid.x] = NONE;
    }
}

@group(0) @binding(1) var<storage, read> lk_pkey: array<u32>;
@group(0) @binding(2) var<storage, read> lk_bits: array<u32>;
@group(0) @binding(3) var<storage, read> lk_prefix: array<u32>;
@group(0) @binding(4) var<storage, read_write> lk_head: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> lk_next: array<u32>;

// Site index of an active key (the lookup of sparse_set.wgsl), NONE past cap.
fn lookup(key: u32) -> u32 {
    let m = lk_bits[key >> 5u];
    let i = lk_prefix[key >> 5u] + countOneBits(m & ((1u << (key & 31u)) - 1u));
    return select(NONE, i, i < v.cap);
}

// Pushes every voxelized point onto its voxel's list.
@compute @workgroup_size(64)
fn link(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if i >= v.pcap || b >= v.batch {
        return;
    }
    let slot = b * v.pcap + i;
    let key = lk_pkey[slot];
    if key == NONE {
        return;
    }
    let o = lookup(key);
    if o != NONE {
        lk_next[slot] = atomicExchange(&lk_head[o], slot);
    }
}

@group(0) @binding(1) var<storage, read> mn_pts: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> mn_head: array<u32>;
@group(0) @binding(3) var<storage, read> mn_next: array<u32>;
@group(0) @binding(4) var<storage, read> mn_count: array<u32>;
@group(0) @binding(5) var<storage, read_write> mn_feat: array<vec4<f32>>;

// Mean of each voxel's points, summed in ascending slot order.
@compute @workgroup_size(64)
fn mean(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    if o >= mn_count[0] {
        return;
    }
    let limit = v.batch * v.pcap;
    var n = 0u;
    var s = mn_head[o];
    while s != NONE && n < limit {
        n++;
        s = mn_next[s];
    }
    var sum = vec4<f32>(0.0);
    var prev = 0u;
    for (var r = 0u; r < n; r++) {
        var best = NONE;
        s = mn_head[o];
        for (var j = 0u; j < n; j++) {
            if (r == 0u || s > prev) && s < best {
                best = s;
            }
            s = mn_next[s];
        }
        sum += mn_pts[best];
        prev = best;
    }
    mn_feat[o] = sum / f32(max(n, 1u));
}
