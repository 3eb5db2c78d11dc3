// Layer-norm over the last dimension of x[rows, d], with affine gamma/beta.

struct Params {
    rows: u32,
    d: u32,
    eps: f32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> gamma: array<f32>;
@group(0) @binding(3) var<storage, read> beta: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn layer_norm(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= p.rows {
        return;
    }
    let base = r * p.d;
    var mean = 0.0;
    for (var k = 0u; k < p.d; k++) {
        mean += x[base + k];
    }
    mean /= f32(p.d);
    var var_ = 0.0;
    for (var k = 0u; k < p.d; k++) {
        let c = x[base + k] - mean;
        var_ += c * c;
    }
    let inv = inverseSqrt(var_ / f32(p.d) + p.eps);
    for (var k = 0u; k < p.d; k++) {
        y[base + k] = (x[base + k] - mean) * inv * gamma[k] + beta[k];
    }
}
