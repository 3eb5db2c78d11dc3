// Global max-pool over H×W: x[B·C, H·W] → y[B·C].

struct Params {
    planes: u32,
    area: u32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn global_max(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= p.planes {
        return;
    }
    let base = i * p.area;
    var m = x[base];
    for (var k = 1u; k < p.area; k++) {
        m = max(m, x[base + k]);
    }
    y[i] = m;
}
