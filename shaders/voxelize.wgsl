// Crop into the reference box frame, dynamic voxelization and the
// per-voxel mean of all 4 point features (docs/stage1.md §2.2, §2.4, §3).
//
// All batch items share the cloud's rows: item b owns rows
// [first_b, first_b + count_b) (ascending, disjoint), and the crop keeps
// every row in its slot (slot = row), with `item[slot]` the item of a kept
// point or NONE. The voxel mean is an exact 64-bit integer sum of scaled
// features (atomics, order-free), so it is bitwise identical from run to
// run and costs O(1) per point however many points share a voxel.

// NONE, SITE_GROUP and ACC_WORDS come from the prelude (ops::PRELUDE).

// ---- crop --------------------------------------------------------------------

// Three scalars (align 4, no padding) as a vector.
fn vec3_of(a: array<f32, 3>) -> vec3<f32> {
    return vec3<f32>(a[0], a[1], a[2]);
}

struct CropItem {
    // Box center c (global, rounded to f32): c_hi.
    center: array<f32, 3>,
    // First row of the item in `cloud`.
    first: u32,
    // Box rotation R (box → global), row-major.
    rot: array<f32, 9>,
    // Rows of the item.
    count: u32,
    // The rest of the center: c_lo = c − c_hi rounded to f32.
    center_lo: array<f32, 3>,
}

struct Crop {
    batch: u32,
    // Rows in `cloud` (its length / 4), the point slots.
    points: u32,
    // Crop range in the box frame (strict).
    lo: array<f32, 3>,
    hi: array<f32, 3>,
}

@group(0) @binding(0) var<storage, read> c: Crop;
@group(0) @binding(1) var<storage, read_write> cr_counts: array<atomic<u32>>;
@group(0) @binding(1) var<storage, read> cr_cloud: array<f32>;
@group(0) @binding(2) var<storage, read> cr_items: array<CropItem>;
@group(0) @binding(3) var<storage, read_write> cr_pts: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cr_item: array<u32>;
@group(0) @binding(5) var<storage, read_write> cr_count: array<atomic<u32>>;

// counts[b] = 0 for every item, and the invalid-items flag counts[batch] = 0.
@compute @workgroup_size(SITE_GROUP)
fn crop_reset(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x <= c.batch {
        atomicStore(&cr_counts[gid.x], 0u);
    }
}

// The item owning `row`: the last item whose range starts at or before it,
// if the row lies inside that range (binary search; items ascend by first).
fn item_of(row: u32) -> u32 {
    var lo = 0u;
    var hi = c.batch;
    while hi - lo > 1u {
        let mid = (lo + hi) / 2u;
        if cr_items[mid].first <= row {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let it = cr_items[lo];
    return select(NONE, lo, it.first <= row && row - it.first < it.count);
}

// p′ = Rᵀ·(p − c) with c = c_hi + c_lo; kept iff lo < p′ < hi on x, y, z (strict). Intensity as is.
@compute @workgroup_size(SITE_GROUP)
fn crop(@builtin(global_invocation_id) gid: vec3<u32>) {
    let row = gid.x;
    if row >= c.points {
        return;
    }
    let b = item_of(row);
    var kept = false;
    var q = vec4<f32>(0.0);
    if b != NONE {
        let item = cr_items[b];
        let s = row * 4u;
        // (p − c_hi) − c_lo: exact first difference near the box, one rounding.
        let near = vec3<f32>(cr_cloud[s], cr_cloud[s + 1u], cr_cloud[s + 2u]) - vec3_of(item.center);
        let d = near - vec3_of(item.center_lo);
        let r = item.rot;
        let v = vec3<f32>(
            r[0] * d.x + r[3] * d.y + r[6] * d.z,
            r[1] * d.x + r[4] * d.y + r[7] * d.z,
            r[2] * d.x + r[5] * d.y + r[8] * d.z,
        );
        kept = all(vec3_of(c.lo) < v) && all(v < vec3_of(c.hi));
        q = vec4<f32>(v, cr_cloud[s + 3u]);
    }
    cr_pts[row] = select(vec4<f32>(0.0), q, kept);
    cr_item[row] = select(NONE, b, kept);
    if kept {
        atomicAdd(&cr_count[b], 1u);
    }
}

@group(0) @binding(1) var<storage, read> ce_items: array<CropItem>;
@group(0) @binding(2) var<storage, read_write> ce_count: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> ce_pts: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> ce_item: array<u32>;

// Flags an item without rows, outside the buffer or not after the item
// before it; an item that kept no point gets the single point (0, 0, 0, 0)
// in its first slot.
@compute @workgroup_size(SITE_GROUP)
fn crop_empty(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if b >= c.batch {
        return;
    }
    let it = ce_items[b];
    var bad = it.count == 0u || it.count > c.points || it.first > c.points - it.count;
    if b > 0u {
        let before = ce_items[b - 1u];
        bad = bad || before.first > it.first || it.first - before.first < before.count;
    }
    if bad {
        atomicOr(&ce_count[c.batch], 1u);
        return;
    }
    if atomicLoad(&ce_count[b]) == 0u {
        ce_pts[it.first] = vec4<f32>(0.0);
        ce_item[it.first] = b;
    }
}

// ---- sweep gather: one shared sweep, cut for every item on the GPU -------------
//
// The robot case: every target crops the same sweep. Instead of the host
// cutting each target's points and uploading them (the crop's input above),
// the sweeps are uploaded once and each item (a target's previous or current
// frame) takes the rows of its source that lie within R of its box centre in
// x and y (the disc of the host's cut, stage1::program::near_box), in
// source order, packed into the crop's cloud buffer item after item; the
// items' first and count are written here too. Three steps: each block of
// SWEEP_BLOCK source rows counts its kept rows (sweep_count), each item
// scans its block counts (sweep_scan), and each block writes its kept rows
// where the scans put them (sweep_scatter). An item that keeps nothing
// gets the host's empty-crop row, 1 km above its box. When the items need
// more rows than the cloud holds, nothing is packed and the overflow flag
// is set (the host then cuts on the CPU).

struct Sweep {
    // Items (2 per target: previous, current).
    items: u32,
    // Rows of the cloud buffer.
    points: u32,
    // Block counts per item the scan buffer holds.
    blocks_cap: u32,
    // R² of the disc, m².
    r2: f32,
}

// An item's source: rows first .. first + count of the sweeps buffer.
struct Source {
    first: u32,
    count: u32,
}

@group(0) @binding(0) var<storage, read> g: Sweep;
@group(0) @binding(1) var<storage, read> sw_sweeps: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> sw_sources: array<Source>;
@group(0) @binding(3) var<storage, read> sw_items: array<CropItem>;
// Kept rows per (item, block), [items, blocks_cap].
@group(0) @binding(4) var<storage, read_write> sw_blocks: array<u32>;
// sweep_scan: [blocks of the longest source, items, 1], the indirect
// arguments of the other two steps (written by the host each frame); the
// block counts, turned into each item's exclusive prefix sums; the kept
// rows per item.
@group(0) @binding(1) var<storage, read> sn_args: array<u32>;
@group(0) @binding(2) var<storage, read_write> sn_blocks: array<u32>;
@group(0) @binding(3) var<storage, read_write> sn_totals: array<u32>;
@group(0) @binding(3) var<storage, read_write> ss_items: array<CropItem>;
@group(0) @binding(4) var<storage, read> ss_offsets: array<u32>;
@group(0) @binding(5) var<storage, read> ss_totals: array<u32>;
@group(0) @binding(6) var<storage, read_write> ss_cloud: array<vec4<f32>>;
// [overflow (0 or 1), rows the items needed].
@group(0) @binding(7) var<storage, read_write> ss_flag: array<u32>;

var<workgroup> sw_count: atomic<u32>;
var<workgroup> sw_scan: array<u32, SWEEP_BLOCK>;

// Whether point q lies in the disc around centre c_hi + c_lo:
// (q − c_hi) − c_lo in x and y.
fn in_disc(c_hi: array<f32, 3>, c_lo: array<f32, 3>, q: vec4<f32>) -> bool {
    let d = (q.xy - vec2<f32>(c_hi[0], c_hi[1])) - vec2<f32>(c_lo[0], c_lo[1]);
    return dot(d, d) <= g.r2;
}

// Row l of block k of item b's source, and whether the source has it.
fn source_row(b: u32, k: u32, l: u32) -> vec4<f32> {
    let src = sw_sources[b];
    let j = min(k * SWEEP_BLOCK + l, max(src.count, 1u) - 1u);
    return sw_sweeps[src.first + j];
}

fn has_row(b: u32, k: u32, l: u32) -> bool {
    return k * SWEEP_BLOCK + l < sw_sources[b].count;
}

// Inclusive scan of sw_scan over the workgroup (every lane calls it).
fn scan_workgroup(l: u32) {
    for (var s = 1u; s < SWEEP_BLOCK; s *= 2u) {
        var add = 0u;
        if l >= s {
            add = sw_scan[l - s];
        }
        workgroupBarrier();
        sw_scan[l] += add;
        workgroupBarrier();
    }
}

// Workgroup (k, b): the kept rows of block k of item b.
@compute @workgroup_size(SWEEP_BLOCK)
fn sweep_count(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.y;
    let k = wid.x;
    if lid.x == 0u {
        atomicStore(&sw_count, 0u);
    }
    workgroupBarrier();
    let it = sw_items[b];
    if has_row(b, k, lid.x) && in_disc(it.center, it.center_lo, source_row(b, k, lid.x)) {
        atomicAdd(&sw_count, 1u);
    }
    workgroupBarrier();
    if lid.x == 0u {
        sw_blocks[b * g.blocks_cap + k] = atomicLoad(&sw_count);
    }
}

// Workgroup b: the exclusive prefix sums of item b's block counts, in
// place, and its total.
@compute @workgroup_size(SWEEP_BLOCK)
fn sweep_scan(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.x;
    let l = lid.x;
    let blocks = sn_args[0];
    var carry = 0u;
    for (var k0 = 0u; k0 < blocks; k0 += SWEEP_BLOCK) {
        let k = k0 + l;
        var v = 0u;
        if k < blocks {
            v = sn_blocks[b * g.blocks_cap + k];
        }
        sw_scan[l] = v;
        workgroupBarrier();
        scan_workgroup(l);
        if k < blocks {
            sn_blocks[b * g.blocks_cap + k] = carry + sw_scan[l] - v;
        }
        carry += sw_scan[SWEEP_BLOCK - 1u];
        workgroupBarrier();
    }
    if l == 0u {
        sn_totals[b] = carry;
    }
}

// Workgroup (k, b): block k of item b's kept rows, in source order, at
// the item's first row (the rows of the items before it, each at least
// one) plus the block's prefix plus the row's prefix within the block.
@compute @workgroup_size(SWEEP_BLOCK)
fn sweep_scatter(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.y;
    let k = wid.x;
    let l = lid.x;
    var first = 0u;
    var rows = 0u;
    for (var a = 0u; a < g.items; a++) {
        let n = max(ss_totals[a], 1u);
        if a < b {
            first += n;
        }
        rows += n;
    }
    let fits = rows <= g.points;
    // Only the centre is read: workgroup (0, b) writes first and count.
    let c_hi = ss_items[b].center;
    let q = source_row(b, k, l);
    let kept = has_row(b, k, l) && in_disc(c_hi, ss_items[b].center_lo, q);
    sw_scan[l] = u32(kept);
    workgroupBarrier();
    scan_workgroup(l);
    if fits && kept {
        ss_cloud[first + ss_offsets[b * g.blocks_cap + k] + sw_scan[l] - 1u] = q;
    }
    if k == 0u && l == 0u && fits {
        let total = ss_totals[b];
        ss_items[b].first = first;
        ss_items[b].count = max(total, 1u);
        if total == 0u {
            ss_cloud[first] = vec4<f32>(c_hi[0], c_hi[1], c_hi[2] + 1.0e3, 0.0);
        }
    }
    if b == 0u && k == 0u && l == 0u {
        ss_flag[0] = u32(!fits);
        ss_flag[1] = rows;
    }
}

// ---- voxelize ----------------------------------------------------------------

struct Vox {
    batch: u32,
    // Point slots.
    slots: u32,
    // Spatial shape [D, H, W] of the key.
    d: u32,
    h: u32,
    w: u32,
    // Voxelizer grid (x, y, z).
    nx: u32,
    ny: u32,
    nz: u32,
    lo: array<f32, 3>,
    cap: u32,
    size: array<f32, 3>,
}

// A voxel's accumulator (ACC_WORDS): [n, max |f| × 4 (f32 bits), (low, high) × 4].

@group(0) @binding(0) var<storage, read> v: Vox;
@group(0) @binding(1) var<storage, read> vx_pts: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> vx_item: array<u32>;
@group(0) @binding(3) var<storage, read_write> vx_bits: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> vx_pkey: array<u32>;

// c = ⌊(p − lo)/size⌋ in f32 with true division; outside [0, n) the point is dropped.
@compute @workgroup_size(SITE_GROUP)
fn mark(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= v.slots {
        return;
    }
    let b = vx_item[slot];
    var key = NONE;
    if b != NONE {
        let q = vx_pts[slot];
        let f = floor((q.xyz - vec3_of(v.lo)) / vec3_of(v.size));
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
@group(0) @binding(2) var<storage, read_write> rs_acc: array<u32>;

// Empties every voxel's accumulator.
@compute @workgroup_size(SITE_GROUP)
fn reset(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < min(rs_count[0], v.cap) {
        for (var j = 0u; j < ACC_WORDS; j++) {
            rs_acc[gid.x * ACC_WORDS + j] = 0u;
        }
    }
}

@group(0) @binding(1) var<storage, read> ga_pts: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> ga_pkey: array<u32>;
@group(0) @binding(3) var<storage, read> ga_bits: array<u32>;
@group(0) @binding(4) var<storage, read> ga_prefix: array<u32>;
@group(0) @binding(5) var<storage, read_write> ga_acc: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> ga_psite: array<u32>;

// Site index of an active key (the lookup of sparse_set.wgsl), NONE past cap.
fn lookup(key: u32) -> u32 {
    let m = ga_bits[key >> 5u];
    let i = ga_prefix[key >> 5u] + countOneBits(m & ((1u << (key & 31u)) - 1u));
    return select(NONE, i, i < v.cap);
}

// Each voxelized point: its site, and its voxel's count and largest |feature|
// (non-negative f32 bits order as the values do).
@compute @workgroup_size(SITE_GROUP)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= v.slots {
        return;
    }
    let key = ga_pkey[slot];
    var o = NONE;
    if key != NONE {
        o = lookup(key);
    }
    ga_psite[slot] = o;
    if o == NONE {
        return;
    }
    atomicAdd(&ga_acc[o * ACC_WORDS], 1u);
    let q = abs(ga_pts[slot]);
    for (var j = 0u; j < 4u; j++) {
        atomicMax(&ga_acc[o * ACC_WORDS + 1u + j], bitcast<u32>(q[j]));
    }
}

// The power of two that scales a voxel's features so that n of them sum
// below 2^62: |f| < 2^e, n < 2^l, f·2^k < 2^(62 − l). Exponents below −60
// are raised to it (such features add nothing an f32 mean could hold).
fn scale_exponent(amax: f32, n: u32) -> i32 {
    let e = max(frexp(amax).exp, -60);
    let l = 32 - i32(countLeadingZeros(n));
    return 62 - l - e;
}

@group(0) @binding(1) var<storage, read> ac_pts: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> ac_psite: array<u32>;
@group(0) @binding(3) var<storage, read_write> ac_acc: array<atomic<u32>>;

// −v of a 64-bit two's-complement (low, high).
fn negate64(v: vec2<u32>) -> vec2<u32> {
    return vec2<u32>(0u - v.x, ~v.y + select(0u, 1u, v.x == 0u));
}

// Adds f·2^k (truncated to an integer, exact in f32 above 2^24) to the
// 64-bit sum at `at`, as |f|·2^k split into 32-bit halves, negated in two's
// complement when f < 0; the carry of the low word goes to the high word.
fn add64(at: u32, f: f32, k: i32) {
    let x = ldexp(abs(f), k);
    let hi_f = floor(x / 4294967296.0);
    var q = vec2<u32>(u32(x - hi_f * 4294967296.0), u32(hi_f));
    if f < 0.0 {
        q = negate64(q);
    }
    let old = atomicAdd(&ac_acc[at], q.x);
    let carry = select(0u, 1u, old + q.x < old);
    atomicAdd(&ac_acc[at + 1u], q.y + carry);
}

// Each voxelized point's features into its voxel's 64-bit sums.
@compute @workgroup_size(SITE_GROUP)
fn accumulate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= v.slots {
        return;
    }
    let o = ac_psite[slot];
    if o == NONE {
        return;
    }
    let n = atomicLoad(&ac_acc[o * ACC_WORDS]);
    let q = ac_pts[slot];
    for (var j = 0u; j < 4u; j++) {
        let amax = bitcast<f32>(atomicLoad(&ac_acc[o * ACC_WORDS + 1u + j]));
        add64(o * ACC_WORDS + 5u + 2u * j, q[j], scale_exponent(amax, n));
    }
}

@group(0) @binding(1) var<storage, read> mn_count: array<u32>;
@group(0) @binding(2) var<storage, read> mn_acc: array<u32>;
@group(0) @binding(3) var<storage, read_write> mn_feat: array<vec4<f32>>;

// The signed 64-bit (low, high) as f32: magnitude, then sign.
fn to_f32(lo: u32, hi: u32) -> f32 {
    let negative = (hi >> 31u) != 0u;
    var q = vec2<u32>(lo, hi);
    if negative {
        q = negate64(q);
    }
    let m = f32(q.y) * 4294967296.0 + f32(q.x);
    return select(m, -m, negative);
}

// Mean of each voxel's points: sum · 2^−k / n.
@compute @workgroup_size(SITE_GROUP)
fn mean(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    if o >= min(mn_count[0], v.cap) {
        return;
    }
    let n = mn_acc[o * ACC_WORDS];
    var f = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let amax = bitcast<f32>(mn_acc[o * ACC_WORDS + 1u + j]);
        let s = to_f32(mn_acc[o * ACC_WORDS + 5u + 2u * j], mn_acc[o * ACC_WORDS + 6u + 2u * j]);
        f[j] = ldexp(s, -scale_exponent(amax, n)) / f32(max(n, 1u));
    }
    mn_feat[o] = f;
}
