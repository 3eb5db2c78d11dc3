// Sparse 3×3×3 convolution, output-stationary gather-GEMM over a neighbour
// table (see sparse_set.wgsl), and the scatter of a sparse tensor to dense BEV.
//
// y[o, co] = relu?( Σ_k Σ_ci W[k, ci, co] · x[nbr[k, o], ci] + bias[co] (+ res[o, co]) )
// with inactive neighbours (NONE) counting as zero and the sum taken in the
// fixed order k = 0..26, ci = 0..cin−1: every output is written once by one
// invocation, so the result is bitwise reproducible.
//
// Layouts: x [in_cap, cin], y and res [out_cap, cout] (row-major, row = site),
// W [27, cin, cout4] as vec4s, cout4 = cout rounded up to 4 with zero
// weights (spconv's KRSC [cout, 27, cin] repacked once at load),
// nbr [27, out_cap] (u32), count[0] = active output sites.
//
// Lanes run over quads of output channels (pairs of quads when WIDE); a
// workgroup owns a tile of 8 consecutive output sites, and each lane keeps
// its channels' sums for all 8 sites (8 or 16 vec4 accumulators). Per input
// channel a lane loads the 8 sites' activations and its 4 (8) weights and
// does 32 (64) multiply-adds: lavapipe issues every storage load inside a
// loop lane by lane, so loads per multiply-add is what sets its speed.
// Offsets no site of the tile has are skipped. This is the lavapipe
// variant (`conv`); `conv_tiled` below is the one for hardware adapters
// (ops::variant).

override LANES: u32 = 16u;
// Two quads (8 channels) per lane, for wide layers that still fill the lanes.
override WIDE: bool = false;
// NONE, CONV_TILE (sites per tile) and the tiled variant's TILED_* come
// from the prelude (ops::PRELUDE).

struct Params {
    cin: u32,
    cout: u32,
    out_cap: u32,
    relu: u32,
    // 1: add `res`; 0: `res` is a placeholder binding that is never read.
    residual: u32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> nbr: array<u32>;
@group(0) @binding(5) var<storage, read> count: array<u32>;
@group(0) @binding(6) var<storage, read_write> y: array<f32>;
@group(0) @binding(7) var<storage, read> res: array<f32>;

// Neighbour k of tile site j, NONE past the last active site.
fn neighbour(k: u32, o0: u32, j: u32, valid: u32) -> u32 {
    return select(NONE, nbr[k * p.out_cap + o0 + j], j < valid);
}

// First feature of row n (row 0 for NONE; its value is masked by the caller).
fn row(n: u32) -> u32 {
    return select(n, 0u, n == NONE) * p.cin;
}

fn gather(base: u32, ci: u32, ok: bool) -> f32 {
    return select(0.0, x[base + ci], ok);
}

// The sums of output channels 4q .. 4q + 3 (then 4q + 4 .. 4q + 7 when
// WIDE) over the tile of 8 sites starting at site o0, each summed over
// k = 0..26, then ci = 0..cin−1. Channels past cout have zero weights (or,
// for a second quad past the last, the last quad's); the caller does not
// store them.
fn accumulate(o0: u32, q: u32, valid: u32) -> array<vec4<f32>, 16> {
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    var a4 = vec4<f32>(0.0);
    var a5 = vec4<f32>(0.0);
    var a6 = vec4<f32>(0.0);
    var a7 = vec4<f32>(0.0);
    var b0 = vec4<f32>(0.0);
    var b1 = vec4<f32>(0.0);
    var b2 = vec4<f32>(0.0);
    var b3 = vec4<f32>(0.0);
    var b4 = vec4<f32>(0.0);
    var b5 = vec4<f32>(0.0);
    var b6 = vec4<f32>(0.0);
    var b7 = vec4<f32>(0.0);
    for (var k = 0u; k < 27u; k++) {
        let n0 = neighbour(k, o0, 0u, valid);
        let n1 = neighbour(k, o0, 1u, valid);
        let n2 = neighbour(k, o0, 2u, valid);
        let n3 = neighbour(k, o0, 3u, valid);
        let n4 = neighbour(k, o0, 4u, valid);
        let n5 = neighbour(k, o0, 5u, valid);
        let n6 = neighbour(k, o0, 6u, valid);
        let n7 = neighbour(k, o0, 7u, valid);
        if (n0 & n1 & n2 & n3 & n4 & n5 & n6 & n7) == NONE {
            continue;
        }
        let r0 = row(n0);
        let r1 = row(n1);
        let r2 = row(n2);
        let r3 = row(n3);
        let r4 = row(n4);
        let r5 = row(n5);
        let r6 = row(n6);
        let r7 = row(n7);
        let cq = (p.cout + 3u) / 4u;
        // Quad q + 1 of the last quad reads quad q: its sums are not stored.
        var w = k * p.cin * cq + q;
        var w2 = k * p.cin * cq + min(q + 1u, cq - 1u);
        for (var ci = 0u; ci < p.cin; ci++) {
            let x0 = gather(r0, ci, n0 != NONE);
            let x1 = gather(r1, ci, n1 != NONE);
            let x2 = gather(r2, ci, n2 != NONE);
            let x3 = gather(r3, ci, n3 != NONE);
            let x4 = gather(r4, ci, n4 != NONE);
            let x5 = gather(r5, ci, n5 != NONE);
            let x6 = gather(r6, ci, n6 != NONE);
            let x7 = gather(r7, ci, n7 != NONE);
            let wv = wt[w];
            w += cq;
            a0 += wv * x0;
            a1 += wv * x1;
            a2 += wv * x2;
            a3 += wv * x3;
            a4 += wv * x4;
            a5 += wv * x5;
            a6 += wv * x6;
            a7 += wv * x7;
            if WIDE {
                let wv2 = wt[w2];
                w2 += cq;
                b0 += wv2 * x0;
                b1 += wv2 * x1;
                b2 += wv2 * x2;
                b3 += wv2 * x3;
                b4 += wv2 * x4;
                b5 += wv2 * x5;
                b6 += wv2 * x6;
                b7 += wv2 * x7;
            }
        }
    }
    return array<vec4<f32>, 16>(a0, a1, a2, a3, a4, a5, a6, a7, b0, b1, b2, b3, b4, b5, b6, b7);
}

// Epilogue: bias, the optional residual `extra`, ReLU, one store.
fn store(o: u32, co: u32, acc: f32, extra: f32) {
    var v = acc + bias[co] + extra;
    if p.relu != 0u {
        v = max(v, 0.0);
    }
    y[o * p.cout + co] = v;
}

// Stores channels 4q .. 4q + 3 (those below cout) of site o, with `extra` added.
fn store4(o: u32, q: u32, acc: vec4<f32>, extra: vec4<f32>) {
    for (var e = 0u; e < 4u; e++) {
        let co = 4u * q + e;
        if co < p.cout {
            store(o, co, acc[e], extra[e]);
        }
    }
}

// The residual of channels 4q .. 4q + 3 of site o (0 past cout, or
// without a residual).
fn residual4(o: u32, q: u32) -> vec4<f32> {
    var r = vec4<f32>(0.0);
    if p.residual == 0u {
        return r;
    }
    for (var e = 0u; e < 4u; e++) {
        let co = 4u * q + e;
        if co < p.cout {
            r[e] = res[o * p.cout + co];
        }
    }
    return r;
}

// The tile starts at site o0; lane l takes quad q = (l + i·LANES)·per for
// i = 0, 1, … (and q + 1 when WIDE). A dispatch holds at most 65,535
// workgroups, so workgroup g takes tiles g, g + groups, g + 2·groups, … (one
// tile each when the sites fit one dispatch).
@compute @workgroup_size(LANES)
fn conv(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    let n = count[0];
    let quads = (p.cout + 3u) / 4u;
    let per = select(1u, 2u, WIDE);
    let units = (quads + per - 1u) / per;
    for (var o0 = wid.x * CONV_TILE; o0 < n; o0 += groups.x * CONV_TILE) {
        let valid = min(n - o0, CONV_TILE);
        for (var u0 = 0u; u0 < units; u0 += LANES) {
            let q = (u0 + lid.x) * per;
            let acc = accumulate(o0, min(q, quads - 1u), valid);
            if q < quads {
                for (var j = 0u; j < valid; j++) {
                    let o = o0 + j;
                    store4(o, q, acc[j], residual4(o, q));
                    if WIDE {
                        store4(o, q + 1u, acc[8u + j], residual4(o, q + 1u));
                    }
                }
            }
        }
    }
}

// ---- the tiled variant, for hardware adapters (docs/gpu-runtime.md §5.3) ----
//
// The same sums as `conv`, in the same order with SLICES = 1 (k = 0..26
// over the offsets some site of the tile has, then ci = 0..cin−1, one
// invocation per output; with SLICES = 2 the even and the odd offsets
// are summed apart and then added), on a different schedule: a workgroup of TILED_LANES lanes owns a
// tile of TILED_SITES consecutive output sites. It reads the tile's 27 rows
// of the neighbour table once into workgroup memory, then, per offset and
// per chunk of TILED_K input channels, stages the gathered activations
// [sites × TILED_K] and the weights [TILED_K × channel tile] in workgroup
// memory, where every lane reads them. Lanes form QUADS columns (a quad
// of output channels each) × TILED_LANES / QUADS rows; a lane sums its quad
// for the sites row, row + rows, … of the tile (TILED_SITES·QUADS /
// TILED_LANES sites). Layers wider than TILED_QUADS quads take their
// channels in several channel tiles. With SLICES = 2 (split-K over the
// offsets, for the small sets of batch 1) the workgroup has twice the
// lanes: slice s sums the tile's offsets s, s + 2, … with its own staging,
// and slice 1 hands its sums to slice 0 at the end (channel tiles of at
// most TILED_QUADS / 2 quads, so both slices' weights fit).

// Quads of output channels per channel tile: a power of two, 2..TILED_QUADS / SLICES.
override QUADS: u32 = 8u;
// Slices of the sum over offsets: 1 or 2, each of TILED_LANES lanes.
override SLICES: u32 = 1u;
// Input channels per staged chunk.
const TILED_K: u32 = 8u;

// Input row offset (site · cin) of each tile site's neighbour k at
// [k · TILED_SITES + j], NONE for no neighbour or past the last site.
var<workgroup> tl_rows: array<u32, 27u * TILED_SITES>;
// Whether some site of the tile has neighbour k, per k.
var<workgroup> tl_used: array<u32, 27>;
// The offsets some site has, ascending, and how many.
var<workgroup> tl_taps: array<u32, 27>;
var<workgroup> tl_ntaps: u32;
// Activations [TILED_SITES, TILED_K] and weights [TILED_K, QUADS] of one
// chunk, per slice; after the offsets, tl_w carries slice 1's sums.
var<workgroup> tl_x: array<f32, 2u * TILED_SITES * TILED_K>;
var<workgroup> tl_w: array<vec4<f32>, TILED_K * TILED_QUADS>;

// Reads the neighbour rows of the tile at o0 (valid sites) into tl_rows and
// returns the number of offsets some site has, listed in tl_taps (uniform).
fn stage_tile(l: u32, o0: u32, valid: u32) -> u32 {
    for (var e = l; e < 27u * TILED_SITES; e += TILED_LANES * SLICES) {
        let j = e % TILED_SITES;
        var r = NONE;
        if j < valid {
            let nb = nbr[(e / TILED_SITES) * p.out_cap + o0 + j];
            if nb != NONE {
                r = nb * p.cin;
            }
        }
        tl_rows[e] = r;
    }
    workgroupBarrier();
    if l < 27u {
        var used = 0u;
        for (var j = 0u; j < TILED_SITES; j++) {
            used |= u32(tl_rows[l * TILED_SITES + j] != NONE);
        }
        tl_used[l] = used;
    }
    workgroupBarrier();
    if l == 0u {
        var t = 0u;
        for (var k = 0u; k < 27u; k++) {
            if tl_used[k] != 0u {
                tl_taps[t] = k;
                t++;
            }
        }
        tl_ntaps = t;
    }
    return workgroupUniformLoad(&tl_ntaps);
}

// Stages, for slice s (its lane l), input channels ci0 .. ci0 + TILED_K − 1
// of offset k: the tile's activations (0 for no neighbour or past cin) and
// the weights of quads c0 .. c0 + QUADS − 1 (0 past cin or cout).
fn stage_chunk(l: u32, s: u32, k: u32, ci0: u32, c0: u32) {
    let cq = (p.cout + 3u) / 4u;
    let xo = s * TILED_SITES * TILED_K;
    let wo = s * TILED_K * QUADS;
    for (var e = l; e < TILED_SITES * TILED_K; e += TILED_LANES) {
        let r = tl_rows[k * TILED_SITES + e / TILED_K];
        let ci = ci0 + e % TILED_K;
        var v = 0.0;
        if r != NONE && ci < p.cin {
            v = x[r + ci];
        }
        tl_x[xo + e] = v;
    }
    for (var e = l; e < TILED_K * QUADS; e += TILED_LANES) {
        let ci = ci0 + e / QUADS;
        let q = c0 + e % QUADS;
        var v = vec4<f32>(0.0);
        if ci < p.cin && q < cq {
            v = wt[(k * p.cin + ci) * cq + q];
        }
        tl_w[wo + e] = v;
    }
}

@compute @workgroup_size(TILED_LANES * SLICES)
fn conv_tiled(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    let lg = lid.x;
    let s = lg / TILED_LANES;
    let l = lg % TILED_LANES;
    let n = count[0];
    let cq = (p.cout + 3u) / 4u;
    let col = l % QUADS;
    let row = l / QUADS;
    let rows = TILED_LANES / QUADS;
    let per_lane = TILED_SITES / rows;
    let xo = s * TILED_SITES * TILED_K;
    let wo = s * TILED_K * QUADS;
    // Workgroup g takes tiles g, g + groups, … (more tiles than one dispatch holds).
    for (var o0 = wid.x * TILED_SITES; o0 < n; o0 += groups.x * TILED_SITES) {
        let valid = min(n - o0, TILED_SITES);
        let taps = stage_tile(lg, o0, valid);
        for (var c0 = 0u; c0 < cq; c0 += QUADS) {
            var acc: array<vec4<f32>, TILED_SITES * TILED_QUADS / TILED_LANES>;
            // Slice s takes offsets t0 + s; the bound is the same for all lanes.
            for (var t0 = 0u; t0 < taps; t0 += SLICES) {
                let t = t0 + s;
                let mine = t < taps;
                let k = tl_taps[min(t, taps - 1u)];
                for (var ci0 = 0u; ci0 < p.cin; ci0 += TILED_K) {
                    if mine {
                        stage_chunk(l, s, k, ci0, c0);
                    }
                    workgroupBarrier();
                    if mine {
                        let chunk = min(TILED_K, p.cin - ci0);
                        for (var c = 0u; c < chunk; c++) {
                            let wv = tl_w[wo + c * QUADS + col];
                            for (var j = 0u; j < per_lane; j++) {
                                acc[j] += wv * tl_x[xo + (row + j * rows) * TILED_K + c];
                            }
                        }
                    }
                    workgroupBarrier();
                }
            }
            if SLICES > 1u {
                // Slice 1's sums into slice 0's, one accumulator at a time.
                for (var j = 0u; j < per_lane; j++) {
                    if s == 1u {
                        tl_w[l] = acc[j];
                    }
                    workgroupBarrier();
                    if s == 0u {
                        acc[j] += tl_w[l];
                    }
                    workgroupBarrier();
                }
            }
            let q = c0 + col;
            if s == 0u && q < cq {
                for (var j = 0u; j < per_lane; j++) {
                    let site = row + j * rows;
                    if site < valid {
                        store4(o0 + site, q, acc[j], residual4(o0 + site, q));
                    }
                }
            }
        }
        // tl_rows and tl_taps are rewritten for the next tile.
        workgroupBarrier();
    }
}

// ---- dense BEV: (N, C, D, H, W) viewed as (N, C·D, H, W), channel c·D + d ----

struct Bev {
    batch: u32,
    c: u32,
    d: u32,
    h: u32,
    w: u32,
    total: u32,
}

@group(0) @binding(0) var<storage, read> bev: Bev;
@group(0) @binding(1) var<storage, read> bev_feat: array<f32>;
@group(0) @binding(2) var<storage, read> bev_bits: array<u32>;
@group(0) @binding(3) var<storage, read> bev_prefix: array<u32>;
@group(0) @binding(4) var<storage, read> bev_count: array<u32>;
@group(0) @binding(5) var<storage, read_write> bev_dense: array<f32>;

// One invocation per dense element, striding by the dispatch's invocations
// (a large BEV has more elements than one dispatch has workgroups of 64):
// element ((b·C + c)·D + z)·H·W + yx is the feature c of the site with key
// ((b·D + z)·H·W + yx) when the set has it (its index: the set bits before
// its bit, the active set's perfect hash), else 0. No zeroing pass, no
// scatter: one dispatch, and every element written once.
@compute @workgroup_size(64)
fn bev_gather(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    let plane = bev.h * bev.w;
    let kept = bev_count[0];
    for (var i = gid.x; i < bev.total; i += groups.x * 64u) {
        let yx = i % plane;
        let z = (i / plane) % bev.d;
        let c = (i / (plane * bev.d)) % bev.c;
        let b = i / (plane * bev.d * bev.c);
        let key = (b * bev.d + z) * plane + yx;
        let word = bev_bits[key / 32u];
        let bit = key % 32u;
        var v = 0.0;
        if ((word >> bit) & 1u) != 0u {
            let site = bev_prefix[key / 32u] + countOneBits(word & ((1u << bit) - 1u));
            if site < kept {
                v = bev_feat[site * bev.c + c];
            }
        }
        bev_dense[i] = v;
    }
}
