// Linear layer y = x·Wᵀ + b (PyTorch layout W[out, in]), optional ReLU.
// Each invocation owns a 4 rows × 4 outputs register block.

struct Params {
    rows: u32,
    inp: u32,
    outp: u32,
    relu: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(8, 8)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o0 = gid.x * 4u;
    let r0 = gid.y * 4u;
    if o0 >= p.outp || r0 >= p.rows {
        return;
    }
    var xr: array<u32, 4>;
    var wr: array<u32, 4>;
    for (var i = 0u; i < 4u; i++) {
        xr[i] = min(r0 + i, p.rows - 1u) * p.inp;
        wr[i] = min(o0 + i, p.outp - 1u) * p.inp;
    }
    var acc: array<vec4<f32>, 4>;
    for (var k = 0u; k < p.inp; k++) {
        let wv = vec4<f32>(w[wr[0] + k], w[wr[1] + k], w[wr[2] + k], w[wr[3] + k]);
        for (var i = 0u; i < 4u; i++) {
            acc[i] += x[xr[i] + k] * wv;
        }
    }
    for (var i = 0u; i < 4u; i++) {
        let r = r0 + i;
        if r >= p.rows {
            break;
        }
        for (var j = 0u; j < 4u; j++) {
            let o = o0 + j;
            if o < p.outp {
                var v = acc[i][j] + bias[o];
                if p.relu != 0u {
                    v = max(v, 0.0);
                }
                y[r * p.outp + o] = v;
            }
        }
    }
}
