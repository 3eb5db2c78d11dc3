// Elementwise y = a + b, optionally followed by ReLU.

struct Params {
    n: u32,
    relu: u32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn add(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= p.n {
        return;
    }
    var v = a[i] + b[i];
    if p.relu != 0u {
        v = max(v, 0.0);
    }
    y[i] = v;
}
