// Active sets of sparse 3D tensors and their neighbour tables.
//
// A site is a packed u32 key ((b·D + z)·H + y)·W + x. A set is a
// direct-address table over the key space: an occupancy bitmap `bits`
// (one bit per key) and, after the scan, `prefix[w]` = number of set bits in
// the words before w. The index of an active key is then
// prefix[w] + popcount(bits[w] below its bit): a perfect hash, so the sites
// come out sorted by key (the lexicographic (b, z, y, x) order of spconv's
// voxel list) whatever the order of the inserts, and every run is bitwise
// identical. Marking is atomicOr, so duplicates collapse.
//
// `count` = (sites kept = min(total, cap), total, overflow flag, 0): the
// sites past `cap` are never written anywhere, the flag tells the host.

// From the prelude (ops::PRELUDE): NONE; CHUNK, the words per scan chunk
// (one invocation scans one chunk sequentially); SITE_GROUP.

struct Grid {
    batch: u32,
    d: u32,
    h: u32,
    w: u32,
    words: u32,
    cap: u32,
    chunks: u32,
}

@group(0) @binding(0) var<storage, read> g: Grid;

// ---- clear: bits = 0 --------------------------------------------------------

@group(0) @binding(1) var<storage, read_write> clear_bits: array<u32>;

@compute @workgroup_size(SITE_GROUP)
fn clear(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i < g.words {
        clear_bits[i] = 0u;
    }
}

// ---- scan_chunks: per-chunk exclusive prefix of popcounts --------------------

@group(0) @binding(1) var<storage, read> sc_bits: array<u32>;
@group(0) @binding(2) var<storage, read_write> sc_prefix: array<u32>;
@group(0) @binding(3) var<storage, read_write> sc_chunks: array<u32>;

@compute @workgroup_size(SITE_GROUP)
fn scan_chunks(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if c >= g.chunks {
        return;
    }
    var s = 0u;
    let end = min((c + 1u) * CHUNK, g.words);
    for (var w = c * CHUNK; w < end; w++) {
        sc_prefix[w] = s;
        s += countOneBits(sc_bits[w]);
    }
    sc_chunks[c] = s;
}

// ---- scan_totals: exclusive prefix over chunks, the count and the flag -------

@group(0) @binding(1) var<storage, read_write> st_chunks: array<u32>;
@group(0) @binding(2) var<storage, read_write> st_count: array<u32>;

@compute @workgroup_size(1)
fn scan_totals() {
    var s = 0u;
    for (var c = 0u; c < g.chunks; c++) {
        let t = st_chunks[c];
        st_chunks[c] = s;
        s += t;
    }
    st_count[0] = min(s, g.cap);
    st_count[1] = s;
    st_count[2] = select(0u, 1u, s > g.cap);
    st_count[3] = 0u;
}

// ---- emit: global prefix per word and the sorted key list --------------------

@group(0) @binding(1) var<storage, read> em_bits: array<u32>;
@group(0) @binding(2) var<storage, read_write> em_prefix: array<u32>;
@group(0) @binding(3) var<storage, read> em_chunks: array<u32>;
@group(0) @binding(4) var<storage, read_write> em_keys: array<u32>;

@compute @workgroup_size(SITE_GROUP)
fn emit(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w = gid.x;
    if w >= g.words {
        return;
    }
    let base = em_prefix[w] + em_chunks[w / CHUNK];
    em_prefix[w] = base;
    var m = em_bits[w];
    var i = base;
    while m != 0u && i < g.cap {
        em_keys[i] = w * 32u + firstTrailingBit(m);
        m &= m - 1u;
        i++;
    }
}

// ---- lookups shared by the table builders -----------------------------------

// Key space of the input set (for strided tables: the finer grid).
struct Tables {
    // Input grid (looked up).
    in_d: u32,
    in_h: u32,
    in_w: u32,
    in_cap: u32,
    // Output grid (iterated over).
    out_d: u32,
    out_h: u32,
    out_w: u32,
    out_cap: u32,
    // 1: submanifold (o + k − 1), 2: strided k3 s2 p1 (2o + k − 1).
    stride: u32,
}

@group(0) @binding(0) var<storage, read> t: Tables;
@group(0) @binding(1) var<storage, read> tb_bits: array<u32>;
@group(0) @binding(2) var<storage, read> tb_prefix: array<u32>;
@group(0) @binding(3) var<storage, read> tb_out_keys: array<u32>;
@group(0) @binding(4) var<storage, read> tb_out_count: array<u32>;
@group(0) @binding(5) var<storage, read_write> tb_nbr: array<u32>;

// Site index of `key` in the input set, or NONE when inactive or dropped by overflow.
fn lookup(key: u32) -> u32 {
    let m = tb_bits[key >> 5u];
    let bit = key & 31u;
    if ((m >> bit) & 1u) == 0u {
        return NONE;
    }
    let i = tb_prefix[key >> 5u] + countOneBits(m & ((1u << bit) - 1u));
    return select(NONE, i, i < t.in_cap);
}

// nbr[k·out_cap + o] = input site at offset k of output site o, k = (a·3 + b)·3 + c over (z, y, x).
@compute @workgroup_size(SITE_GROUP)
fn table(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    if o >= tb_out_count[0] {
        return;
    }
    let key = tb_out_keys[o];
    let x = key % t.out_w;
    let y = (key / t.out_w) % t.out_h;
    let bz = key / (t.out_w * t.out_h);
    let z = bz % t.out_d;
    let b = bz / t.out_d;
    for (var k = 0u; k < 27u; k++) {
        // Input coordinate o·s + offset − 1 per axis, as i32 to test the low bound.
        let iz = i32(z * t.stride + k / 9u) - 1;
        let iy = i32(y * t.stride + (k / 3u) % 3u) - 1;
        let ix = i32(x * t.stride + k % 3u) - 1;
        var n = NONE;
        if iz >= 0 && iy >= 0 && ix >= 0 && u32(iz) < t.in_d && u32(iy) < t.in_h && u32(ix) < t.in_w {
            n = lookup(((b * t.in_d + u32(iz)) * t.in_h + u32(iy)) * t.in_w + u32(ix));
        }
        tb_nbr[k * t.out_cap + o] = n;
    }
}

// ---- propose: the output active set of a k3 s2 p1 conv ----------------------

@group(0) @binding(1) var<storage, read> pr_keys: array<u32>;
@group(0) @binding(2) var<storage, read> pr_count: array<u32>;
@group(0) @binding(3) var<storage, read_write> pr_bits: array<atomic<u32>>;

// Outputs o with i = 2o − 1 + k, k ∈ {0,1,2}, 0 ≤ o < n: returns (first, last).
fn outputs(i: u32, n: u32) -> vec2<u32> {
    let lo = i / 2u;
    let hi = min((i + 1u) / 2u, n - 1u);
    return vec2<u32>(lo, hi);
}

// Every input site marks the (up to 8) output sites whose receptive field holds it.
@compute @workgroup_size(SITE_GROUP)
fn propose(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= pr_count[0] {
        return;
    }
    let key = pr_keys[i];
    let x = key % t.in_w;
    let y = (key / t.in_w) % t.in_h;
    let bz = key / (t.in_w * t.in_h);
    let z = bz % t.in_d;
    let b = bz / t.in_d;
    let rz = outputs(z, t.out_d);
    let ry = outputs(y, t.out_h);
    let rx = outputs(x, t.out_w);
    for (var oz = rz.x; oz <= rz.y; oz++) {
        for (var oy = ry.x; oy <= ry.y; oy++) {
            for (var ox = rx.x; ox <= rx.y; ox++) {
                let o = ((b * t.out_d + oz) * t.out_h + oy) * t.out_w + ox;
                atomicOr(&pr_bits[o >> 5u], 1u << (o & 31u));
            }
        }
    }
}
