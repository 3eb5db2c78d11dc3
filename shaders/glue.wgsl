// Glue kernels of the IMM (TrajFormer CVAE) that the generic op families do
// not cover: a time mean, the latent z = μ + σ·ε, appending the fed-back
// token of the autoregressive decoder, a row-broadcast add, and a fused
// residual add + layer-norm with a strided residual input. Every entry
// point uses its own bindings (parameters at 0, tensors from 1).

struct Params {
    a: u32,
    b: u32,
    c: u32,
    d: u32,
}

// mean_rows: y[g, c] = mean over t < len of x[(g·len + t)·width + c].
// a = groups, b = len, c = width.
@group(0) @binding(0) var<storage, read> pm: Params;
@group(0) @binding(1) var<storage, read> mean_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> mean_y: array<f32>;

@compute @workgroup_size(64)
fn mean_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= pm.a * pm.c {
        return;
    }
    let g = i / pm.c;
    let c = i % pm.c;
    var s = 0.0;
    for (var t = 0u; t < pm.b; t++) {
        s += mean_x[(g * pm.b + t) * pm.c + c];
    }
    mean_y[i] = s / f32(pm.b);
}

// latent: zh[r] = [μ + exp(0.5·logvar)·ε (nz), heading (2)] with
// prior[r] = [μ (nz), logvar (nz)]. a = rows, b = nz.
@group(0) @binding(0) var<storage, read> pl: Params;
@group(0) @binding(1) var<storage, read> lat_prior: array<f32>;
@group(0) @binding(2) var<storage, read> lat_eps: array<f32>;
@group(0) @binding(3) var<storage, read> lat_heading: array<f32>;
@group(0) @binding(4) var<storage, read_write> lat_zh: array<f32>;

@compute @workgroup_size(64)
fn latent(@builtin(global_invocation_id) gid: vec3<u32>) {
    let nz = pl.b;
    let i = gid.x;
    if i >= pl.a * (nz + 2u) {
        return;
    }
    let r = i / (nz + 2u);
    let c = i % (nz + 2u);
    if c < nz {
        let mu = lat_prior[r * 2u * nz + c];
        let sigma = exp(0.5 * lat_prior[r * 2u * nz + nz + c]);
        lat_zh[i] = mu + lat_eps[r * nz + c] * sigma;
    } else {
        lat_zh[i] = lat_heading[r * 2u + c - nz];
    }
}

// append_token: tok[r, j] (len rows of `width` per r) copies prev[r, j]
// for j < len − 1; row len − 1 is [y[r, y_len − 1] (2), zh[r] (width − 2)],
// with position (0, 0) when there is no previous token (has_prev = 0, len =
// 1: prev and y are the program's placeholder and never read); y holds
// y_len rows per r.
struct Append {
    rows: u32,
    len: u32,
    width: u32,
    y_len: u32,
    has_prev: u32,
}

@group(0) @binding(0) var<storage, read> pa: Append;
@group(0) @binding(1) var<storage, read> app_prev: array<f32>;
@group(0) @binding(2) var<storage, read> app_y: array<f32>;
@group(0) @binding(3) var<storage, read> app_zh: array<f32>;
@group(0) @binding(4) var<storage, read_write> app_tok: array<f32>;

@compute @workgroup_size(64)
fn append_token(@builtin(global_invocation_id) gid: vec3<u32>) {
    let len = pa.len;
    let width = pa.width;
    let i = gid.x;
    if i >= pa.rows * len * width {
        return;
    }
    let c = i % width;
    let j = (i / width) % len;
    let r = i / (width * len);
    let prev_len = len - 1u;
    if pa.has_prev != 0u && j < prev_len {
        app_tok[i] = app_prev[(r * prev_len + j) * width + c];
    } else if c >= 2u {
        app_tok[i] = app_zh[r * (width - 2u) + c - 2u];
    } else if pa.has_prev == 0u {
        app_tok[i] = 0.0;
    } else {
        app_tok[i] = app_y[(r * pa.y_len + pa.y_len - 1u) * 2u + c];
    }
}

// add_rows: y[row, c] = x[row, c] + t[((row / group) % period)·width + c].
// a = rows, b = width, c = group, d = period.
@group(0) @binding(0) var<storage, read> pr: Params;
@group(0) @binding(1) var<storage, read> add_x: array<f32>;
@group(0) @binding(2) var<storage, read> add_t: array<f32>;
@group(0) @binding(3) var<storage, read_write> add_y: array<f32>;

@compute @workgroup_size(64)
fn add_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= pr.a * pr.b {
        return;
    }
    let row = i / pr.b;
    let c = i % pr.b;
    add_y[i] = add_x[i] + add_t[((row / pr.c) % pr.d) * pr.b + c];
}

// add_layer_norm: y[r] = LayerNorm(x[r·x_stride + x_offset] + u[r]) with
// affine gamma/beta, eps 1e-5 (PyTorch's default): a residual connection
// and its post-norm in one pass; x_stride/x_offset (in rows) pick e.g. the
// last position of each sequence. a = rows, b = d, c = x_stride, d = x_offset.
// LN_EPS comes from the prelude (ops::PRELUDE).
@group(0) @binding(0) var<storage, read> pn: Params;
@group(0) @binding(1) var<storage, read> ln_x: array<f32>;
@group(0) @binding(2) var<storage, read> ln_u: array<f32>;
@group(0) @binding(3) var<storage, read> ln_gamma: array<f32>;
@group(0) @binding(4) var<storage, read> ln_beta: array<f32>;
@group(0) @binding(5) var<storage, read_write> ln_y: array<f32>;

@compute @workgroup_size(64)
fn add_layer_norm(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= pn.a {
        return;
    }
    let d = pn.b;
    let xb = (r * pn.c + pn.d) * d;
    let ub = r * d;
    var mean = 0.0;
    for (var k = 0u; k < d; k++) {
        mean += ln_x[xb + k] + ln_u[ub + k];
    }
    mean /= f32(d);
    var var_ = 0.0;
    for (var k = 0u; k < d; k++) {
        let c = ln_x[xb + k] + ln_u[ub + k] - mean;
        var_ += c * c;
    }
    let inv = inverseSqrt(var_ / f32(d) + LN_EPS);
    for (var k = 0u; k < d; k++) {
        ln_y[ub + k] = (ln_x[xb + k] + ln_u[ub + k] - mean) * inv * ln_gamma[k] + ln_beta[k];
    }
}
