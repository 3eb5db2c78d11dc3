// Numerically stable softmax over the last dimension of x[rows, d].

struct Params {
    rows: u32,
    d: u32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= p.rows {
        return;
    }
    let base = r * p.d;
    var m = x[base];
    for (var k = 1u; k < p.d; k++) {
        m = max(m, x[base + k]);
    }
    var s = 0.0;
    for (var k = 0u; k < p.d; k++) {
        s += exp(x[base + k] - m);
    }
    let inv = 1.0 / s;
    for (var k = 0u; k < p.d; k++) {
        y[base + k] = exp(x[base + k] - m) * inv;
    }
}
