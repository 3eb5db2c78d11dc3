// Row-wise fused networks: one workgroup runs a whole small network for
// one row, its stages separated by barriers instead of dispatches.
//
// `main`: the whole IMM (the TrajFormer CVAE of docs/imm.md, or its MLP
// ablation), one workgroup per (target, sample) row: the past encoder, the
// context mean, the cross-attention memory, the prior, the latent
// z = μ + σ·ε and the autoregressive decoder passes `step_from..step_to`
// (all of them in one dispatch on a hardware adapter).
//
// `head`: Stage 1's head, one workgroup per target: the global max-pool of
// the fuser's last map, the box-aware wlh_mlp added to it, and the
// regression head (docs/stage1.md).
//
// A row's activations live in its own slice of `scratch` (`stride` floats
// from `row · stride`, regions at the `s_*` offsets); `storageBarrier()`
// separates the stages, so only lanes of one workgroup ever share data.
// Every weight sits in the one buffer `w`, each matrix stored [in, out] so
// that neighbouring lanes (neighbouring outputs) read neighbouring words;
// `lin` holds one record per linear layer or layer norm (ops::imm::Lin).
// The activations a lane reads in a matrix-vector product are the same for
// every lane (one broadcast load), the weight is its own.
//
// Exact shortcuts only (docs/imm.md §6.2): the first decoder layer's Q/K/V
// of old positions are kept from the step that added them (its inputs never
// change); before the last step the last decoder layer and the head run for
// the newest position alone; the cross-attention K/V are made once.
//
// MAX_HEAD_PAIRS (half the widest head), LN_EPS, ROW_LANES (lanes per workgroup) and IMM_RECORDS
// (records per transformer layer) come from the prelude (ops::PRELUDE).

struct Params {
    encode: u32,
    step_from: u32,
    step_to: u32,
    rows: u32,
    stride: u32,
    d: u32,
    heads: u32,
    hist: u32,
    horizon: u32,
    nz: u32,
    enc_layers: u32,
    dec_layers: u32,
    mlp_body: u32,
    head_layers: u32,
    scale: f32,
    past_embed: u32,
    past_table: u32,
    dec_embed: u32,
    dec_table: u32,
    p_z: u32,
    fuse_x: u32,
    fuse_c: u32,
    head: u32,
    layers: u32,
    s_in: u32,
    s_x0: u32,
    s_xa: u32,
    s_xb: u32,
    s_qkv0: u32,
    s_qkv: u32,
    s_qc: u32,
    s_att: u32,
    s_proj: u32,
    s_h1: u32,
    s_h2: u32,
    s_hid: u32,
    s_ha: u32,
    s_hb: u32,
    s_mem: u32,
    s_mean: u32,
    s_fctx: u32,
    s_prior: u32,
    s_zh: u32,
    s_tok: u32,
    s_y: u32,
}

// One linear layer (y = x·W + b, W [inp, outp] at w[wo..], b at w[bo..],
// ReLU if relu ≠ 0) or one layer norm (γ at w[wo..], β at w[bo..]). W is
// f32 words, or with HALF pairs of halves: word (k / 2)·outp + o holds
// inputs k (low half) and k + 1 of output o (ops::rowwise::Arena).
struct Lin {
    wo: u32,
    bo: u32,
    inp: u32,
    outp: u32,
    relu: u32,
}

// Records per transformer layer in `lin`, from p.layers + IMM_RECORDS·layer:
// Q/K/V (stacked), self-attention out, cross Q, cross K/V (stacked), cross
// out, linear1, linear2, then the norms after self-attention, after
// cross-attention and after the feed-forward block. Encoder layers leave
// the cross slots and the middle norm unused.
const REC_QKV = 0u;
const REC_OUT = 1u;
const REC_CROSS_Q = 2u;
const REC_CROSS_KV = 3u;
const REC_CROSS_OUT = 4u;
const REC_LINEAR1 = 5u;
const REC_LINEAR2 = 6u;
const REC_NORM1 = 7u;
const REC_NORM2 = 8u;
const REC_NORM_LAST = 9u;

// Bindings 1-4 are every entry point's; 5 on are its own.
@group(0) @binding(1) var<storage, read> lin: array<Lin>;
@group(0) @binding(2) var<storage, read> w: array<u32>;

// The arena's matrices are halves (ops::variant::WeightFormat::F16).
override HALF: bool = false;

// The arena's f32 word at i (a bias, a norm's γ or β, a table entry).
fn wf(i: u32) -> f32 {
    return bitcast<f32>(w[i]);
}

// W[k][o] and W[k + 1][o] of l, for even k.
fn w_pair(l: Lin, k: u32, o: u32) -> vec2<f32> {
    if HALF {
        return unpack2x16float(w[l.wo + (k / 2u) * l.outp + o]);
    }
    return vec2<f32>(wf(l.wo + k * l.outp + o), wf(l.wo + (k + 1u) * l.outp + o));
}

// W[k][o] of l.
fn w_one(l: Lin, k: u32, o: u32) -> f32 {
    if HALF {
        return unpack2x16float(w[l.wo + (k / 2u) * l.outp + o])[k % 2u];
    }
    return wf(l.wo + k * l.outp + o);
}
@group(0) @binding(3) var<storage, read_write> scratch: array<f32>;
@group(0) @binding(4) var<storage, read_write> output: array<f32>;

// The IMM's parameters and inputs.
@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(5) var<storage, read> features: array<f32>;
@group(0) @binding(6) var<storage, read> heading: array<f32>;
@group(0) @binding(7) var<storage, read> eps: array<f32>;

var<workgroup> stats: array<vec2<f32>, ROW_LANES>;
var<private> lane: u32;
var<private> base: u32;

// Rows r0..r1 of y (row stride ys) = rows of x (stride xs) through l,
// four rows per weight load, eight inputs per loop iteration (llvmpipe's
// loop cap, ops::rowwise::LLVMPIPE_LOOP_CAP).
fn linear(l: Lin, x: u32, xs: u32, y: u32, ys: u32, r0: u32, r1: u32) {
    for (var o = lane; o < l.outp; o += ROW_LANES) {
        for (var r = r0; r < r1; r += 4u) {
            let last = r1 - 1u;
            let x0 = base + x + r * xs;
            let x1 = base + x + min(r + 1u, last) * xs;
            let x2 = base + x + min(r + 2u, last) * xs;
            let x3 = base + x + min(r + 3u, last) * xs;
            var a0 = 0.0;
            var a1 = 0.0;
            var a2 = 0.0;
            var a3 = 0.0;
            var k = 0u;
            for (; k + 8u <= l.inp; k += 8u) {
                let w01 = w_pair(l, k, o);
                let w23 = w_pair(l, k + 2u, o);
                let w45 = w_pair(l, k + 4u, o);
                let w67 = w_pair(l, k + 6u, o);
                let w0 = w01.x;
                let w1 = w01.y;
                let w2 = w23.x;
                let w3 = w23.y;
                let w4 = w45.x;
                let w5 = w45.y;
                let w6 = w67.x;
                let w7 = w67.y;
                a0 += w0 * scratch[x0 + k] + w1 * scratch[x0 + k + 1u] + w2 * scratch[x0 + k + 2u] + w3 * scratch[x0 + k + 3u];
                a1 += w0 * scratch[x1 + k] + w1 * scratch[x1 + k + 1u] + w2 * scratch[x1 + k + 2u] + w3 * scratch[x1 + k + 3u];
                a2 += w0 * scratch[x2 + k] + w1 * scratch[x2 + k + 1u] + w2 * scratch[x2 + k + 2u] + w3 * scratch[x2 + k + 3u];
                a3 += w0 * scratch[x3 + k] + w1 * scratch[x3 + k + 1u] + w2 * scratch[x3 + k + 2u] + w3 * scratch[x3 + k + 3u];
                a0 += w4 * scratch[x0 + k + 4u] + w5 * scratch[x0 + k + 5u] + w6 * scratch[x0 + k + 6u] + w7 * scratch[x0 + k + 7u];
                a1 += w4 * scratch[x1 + k + 4u] + w5 * scratch[x1 + k + 5u] + w6 * scratch[x1 + k + 6u] + w7 * scratch[x1 + k + 7u];
                a2 += w4 * scratch[x2 + k + 4u] + w5 * scratch[x2 + k + 5u] + w6 * scratch[x2 + k + 6u] + w7 * scratch[x2 + k + 7u];
                a3 += w4 * scratch[x3 + k + 4u] + w5 * scratch[x3 + k + 5u] + w6 * scratch[x3 + k + 6u] + w7 * scratch[x3 + k + 7u];
            }
            for (; k < l.inp; k++) {
                let wv = w_one(l, k, o);
                a0 += wv * scratch[x0 + k];
                a1 += wv * scratch[x1 + k];
                a2 += wv * scratch[x2 + k];
                a3 += wv * scratch[x3 + k];
            }
            let acc = array<f32, 4>(a0, a1, a2, a3);
            let bv = wf(l.bo + o);
            for (var i = 0u; i < min(4u, r1 - r); i++) {
                var v = acc[i] + bv;
                if l.relu != 0u {
                    v = max(v, 0.0);
                }
                scratch[base + y + (r + i) * ys + o] = v;
            }
        }
    }
    storageBarrier();
}

// Rows r0..r1 of y = LayerNorm(a + u) (all of width d, γ and β of n).
fn add_norm(n: Lin, a: u32, u: u32, y: u32, r0: u32, r1: u32) {
    let d = p.d;
    let r = r0 + lane;
    if r < r1 {
        let ra = base + a + r * d;
        let ru = base + u + r * d;
        // d is even (ImmConfig::validate): two columns per iteration.
        var mean = 0.0;
        for (var k = 0u; k < d; k += 2u) {
            mean += scratch[ra + k] + scratch[ru + k];
            mean += scratch[ra + k + 1u] + scratch[ru + k + 1u];
        }
        mean /= f32(d);
        var var_ = 0.0;
        for (var k = 0u; k < d; k += 2u) {
            let c0 = scratch[ra + k] + scratch[ru + k] - mean;
            let c1 = scratch[ra + k + 1u] + scratch[ru + k + 1u] - mean;
            var_ += c0 * c0;
            var_ += c1 * c1;
        }
        stats[lane] = vec2<f32>(mean, inverseSqrt(var_ / f32(d) + LN_EPS));
    }
    workgroupBarrier();
    for (var i = lane; i < (r1 - r0) * d; i += ROW_LANES) {
        let row = r0 + i / d;
        let k = i % d;
        let st = stats[row - r0];
        let v = scratch[base + a + row * d + k] + scratch[base + u + row * d + k];
        scratch[base + y + row * d + k] = (v - st.x) * st.y * wf(n.wo + k) + wf(n.bo + k);
    }
    storageBarrier();
}

// Rows r0..r1 of o (width d) = multi-head attention of the queries at q
// (row stride qs) over rows 0..lk of the keys at k and values at v (row
// stride kvs), with an online softmax; one lane per (row, head). The head
// width is even (d is, and so is d / heads where the config allows it;
// a last odd column is taken on its own).
fn attend(q: u32, qs: u32, k: u32, v: u32, kvs: u32, lk: u32, o: u32, r0: u32, r1: u32) {
    let dh = p.d / p.heads;
    let pairs = dh / 2u;
    let odd = dh % 2u;
    for (var t = lane; t < (r1 - r0) * p.heads; t += ROW_LANES) {
        let h = t % p.heads;
        let r = r0 + t / p.heads;
        var qv: array<vec2<f32>, MAX_HEAD_PAIRS>;
        var acc: array<vec2<f32>, MAX_HEAD_PAIRS>;
        let qb = base + q + r * qs + h * dh;
        for (var e = 0u; e < pairs + odd; e++) {
            let e1 = min(2u * e + 1u, dh - 1u);
            qv[e] = vec2<f32>(scratch[qb + 2u * e], select(scratch[qb + e1], 0.0, 2u * e + 1u >= dh)) * p.scale;
        }
        var m = -3.4028235e38;
        var l = 0.0;
        for (var j = 0u; j < lk; j++) {
            let kb = base + k + j * kvs + h * dh;
            var s = 0.0;
            for (var e = 0u; e < pairs + odd; e++) {
                let e1 = min(2u * e + 1u, dh - 1u);
                s += dot(qv[e], vec2<f32>(scratch[kb + 2u * e], scratch[kb + e1]));
            }
            let m_new = max(m, s);
            let corr = exp(m - m_new);
            let pj = exp(s - m_new);
            l = l * corr + pj;
            let vb = base + v + j * kvs + h * dh;
            for (var e = 0u; e < pairs + odd; e++) {
                let e1 = min(2u * e + 1u, dh - 1u);
                acc[e] = acc[e] * corr + pj * vec2<f32>(scratch[vb + 2u * e], scratch[vb + e1]);
            }
            m = m_new;
        }
        let ob = base + o + r * p.d + h * dh;
        for (var e = 0u; e < pairs + odd; e++) {
            scratch[ob + 2u * e] = acc[e].x / l;
            if 2u * e + 1u < dh {
                scratch[ob + 2u * e + 1u] = acc[e].y / l;
            }
        }
    }
    storageBarrier();
}

// One post-norm transformer layer (records from `rec`) over rows 0..len of
// x into rows r0..len of `out`: rows `cached`..len of its Q/K/V are made
// into `qkv` (the rows before are kept from earlier passes), queries
// r0..len attend over every row, and with `cross` the memory at `mem`
// (p.hist rows of K/V) feeds the cross-attention.
fn layer(rec: u32, cross: bool, x: u32, len: u32, r0: u32, cached: u32, qkv: u32, mem: u32, out: u32) {
    let d = p.d;
    linear(lin[rec + REC_QKV], x, d, qkv, 3u * d, cached, len);
    attend(qkv, 3u * d, qkv + d, qkv + 2u * d, 3u * d, len, p.s_att, r0, len);
    linear(lin[rec + REC_OUT], p.s_att, d, p.s_proj, d, r0, len);
    add_norm(lin[rec + REC_NORM1], x, p.s_proj, p.s_h1, r0, len);
    var h = p.s_h1;
    if cross {
        linear(lin[rec + REC_CROSS_Q], p.s_h1, d, p.s_qc, d, r0, len);
        attend(p.s_qc, d, mem, mem + d, 2u * d, p.hist, p.s_att, r0, len);
        linear(lin[rec + REC_CROSS_OUT], p.s_att, d, p.s_proj, d, r0, len);
        add_norm(lin[rec + REC_NORM2], p.s_h1, p.s_proj, p.s_h2, r0, len);
        h = p.s_h2;
    }
    let ff = lin[rec + REC_LINEAR1];
    linear(ff, h, d, p.s_hid, ff.outp, r0, len);
    linear(lin[rec + REC_LINEAR2], p.s_hid, ff.outp, p.s_proj, d, r0, len);
    add_norm(lin[rec + REC_NORM_LAST], h, p.s_proj, out, r0, len);
}

// Rows r0..r1 of y (width d) += the table rows at w[table..].
fn add_table(table: u32, y: u32, r0: u32, r1: u32) {
    let d = p.d;
    for (var i = lane; i < (r1 - r0) * d; i += ROW_LANES) {
        let j = base + y + r0 * d + i;
        scratch[j] += wf(table + r0 * d + i);
    }
    storageBarrier();
}

// The part before the decoder: the past encoder (docs/imm.md §4), the
// context mean c̄, the memory K/V of every decoder layer, the prior and
// z = μ + exp(logvar / 2)·ε with the heading (docs/imm.md §5).
fn encode(row: u32) {
    let d = p.d;
    let hist = p.hist;
    let nz = p.nz;
    let trajformer = p.mlp_body == 0u;
    for (var i = lane; i < hist * 6u; i += ROW_LANES) {
        scratch[base + p.s_in + i] = features[row * hist * 6u + i];
    }
    storageBarrier();
    linear(lin[p.past_embed], p.s_in, 6u, p.s_xa, d, 0u, hist);
    add_table(p.past_table, p.s_xa, 0u, hist);
    var x = p.s_xa;
    if trajformer {
        for (var l = 0u; l < p.enc_layers; l++) {
            let out = select(p.s_xa, p.s_xb, x == p.s_xa);
            layer(p.layers + l * IMM_RECORDS, false, x, hist, 0u, 0u, p.s_qkv, 0u, out);
            x = out;
        }
    }
    // The context mean c̄, the memory K/V of every decoder layer, the prior.
    for (var c = lane; c < d; c += ROW_LANES) {
        var s = 0.0;
        for (var t = 0u; t < hist; t++) {
            s += scratch[base + x + t * d + c];
        }
        scratch[base + p.s_mean + c] = s / f32(hist);
    }
    storageBarrier();
    if trajformer {
        for (var l = 0u; l < p.dec_layers; l++) {
            let rec = p.layers + (p.enc_layers + l) * IMM_RECORDS;
            linear(lin[rec + REC_CROSS_KV], x, d, p.s_mem + l * hist * 2u * d, 2u * d, 0u, hist);
        }
    } else {
        linear(lin[p.fuse_c], p.s_mean, d, p.s_fctx, d, 0u, 1u);
    }
    linear(lin[p.p_z], p.s_mean, d, p.s_prior, 2u * nz, 0u, 1u);
    // z = μ + exp(logvar / 2)·ε, then the heading (docs/imm.md §5).
    for (var c = lane; c < nz + 2u; c += ROW_LANES) {
        var v: f32;
        if c < nz {
            let mu = scratch[base + p.s_prior + c];
            let sigma = exp(0.5 * scratch[base + p.s_prior + nz + c]);
            v = mu + eps[row * nz + c] * sigma;
        } else {
            v = heading[row * 2u + c - nz];
        }
        scratch[base + p.s_zh + c] = v;
    }
    storageBarrier();
}

@compute @workgroup_size(ROW_LANES)
fn main(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    lane = li;
    let row = wid.x;
    base = row * p.stride;
    let d = p.d;
    let hist = p.hist;
    let nz = p.nz;
    let width = nz + 4u;
    let trajformer = p.mlp_body == 0u;

    if p.encode != 0u {
        encode(row);
    }

    // The autoregressive decoder (docs/imm.md §6).
    for (var step = p.step_from; step < p.step_to; step++) {
        let len = step + 1u;
        // Token `step`: the previous step's newest position (or 0), z, heading.
        for (var c = lane; c < width; c += ROW_LANES) {
            var v = 0.0;
            if c >= 2u {
                v = scratch[base + p.s_zh + c - 2u];
            } else if step > 0u {
                v = scratch[base + p.s_y + (step - 1u) * 2u + c];
            }
            scratch[base + p.s_tok + step * width + c] = v;
        }
        storageBarrier();
        linear(lin[p.dec_embed], p.s_tok, width, p.s_x0, d, step, len);
        add_table(p.dec_table, p.s_x0, step, len);
        let final_pass = len == p.horizon;
        var r0 = 0u;
        if !final_pass {
            r0 = step;
        }
        var feat = p.s_x0;
        if trajformer {
            for (var l = 0u; l < p.dec_layers; l++) {
                let rec = p.layers + (p.enc_layers + l) * IMM_RECORDS;
                let top = l + 1u == p.dec_layers;
                let out = select(p.s_xa, p.s_xb, feat == p.s_xa);
                let first = l == 0u;
                layer(
                    rec,
                    true,
                    feat,
                    len,
                    select(0u, r0, top),
                    select(0u, step, first),
                    select(p.s_qkv, p.s_qkv0, first),
                    p.s_mem + l * hist * 2u * d,
                    out,
                );
                feat = out;
            }
        } else {
            linear(lin[p.fuse_x], p.s_x0, d, p.s_xa, d, r0, len);
            for (var i = lane; i < (len - r0) * d; i += ROW_LANES) {
                scratch[base + p.s_xa + r0 * d + i] += scratch[base + p.s_fctx + i % d];
            }
            storageBarrier();
            feat = p.s_xa;
        }
        // The output head: out_mlp then out_fc, into rows r0..len of y.
        var h = feat;
        var hw = d;
        for (var i = 0u; i < p.head_layers; i++) {
            let l = lin[p.head + i];
            var out = select(p.s_ha, p.s_hb, h == p.s_ha);
            if i + 1u == p.head_layers {
                out = p.s_y;
            }
            linear(l, h, hw, out, l.outp, r0, len);
            h = out;
            hw = l.outp;
        }
    }
    if p.step_to == p.horizon {
        for (var i = lane; i < p.horizon * 2u; i += ROW_LANES) {
            output[row * p.horizon * 2u + i] = scratch[base + p.s_y + i];
        }
    }
}

// Stage 1's head. Records in `lin`: with box_aware, wlh_mlp's two layers at
// 0 and 1; the regression head's `layers` layers from `first`.
struct Head {
    rows: u32,
    stride: u32,
    feat: u32,
    cells: u32,
    box_aware: u32,
    first: u32,
    layers: u32,
    s_f: u32,
    s_a: u32,
    s_b: u32,
    s_wlh: u32,
}

@group(0) @binding(0) var<storage, read> ph: Head;
// The fuser's last map [targets, feat, cells] and each box's w, l, h.
@group(0) @binding(5) var<storage, read> hd_map: array<f32>;
@group(0) @binding(6) var<storage, read> hd_wlh: array<f32>;

@compute @workgroup_size(ROW_LANES)
fn head(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    lane = li;
    let t = wid.x;
    base = t * ph.stride;
    let feat = ph.feat;
    for (var c = lane; c < feat; c += ROW_LANES) {
        let m0 = (t * feat + c) * ph.cells;
        var m = hd_map[m0];
        for (var k = 1u; k < ph.cells; k++) {
            m = max(m, hd_map[m0 + k]);
        }
        scratch[base + ph.s_f + c] = m;
    }
    if lane < 3u {
        scratch[base + ph.s_wlh + lane] = hd_wlh[t * 3u + lane];
    }
    storageBarrier();
    if ph.box_aware != 0u {
        let l0 = lin[0];
        linear(l0, ph.s_wlh, 3u, ph.s_a, l0.outp, 0u, 1u);
        linear(lin[1], ph.s_a, l0.outp, ph.s_b, feat, 0u, 1u);
        for (var c = lane; c < feat; c += ROW_LANES) {
            scratch[base + ph.s_f + c] += scratch[base + ph.s_b + c];
        }
        storageBarrier();
    }
    var x = ph.s_f;
    var width = feat;
    for (var i = 0u; i < ph.layers; i++) {
        let l = lin[ph.first + i];
        let out = select(ph.s_a, ph.s_b, x == ph.s_a);
        linear(l, x, width, out, l.outp, 0u, 1u);
        x = out;
        width = l.outp;
    }
    for (var k = lane; k < width; k += ROW_LANES) {
        output[t * width + k] = scratch[base + x + k];
    }
}
