// Linear layer y = x·Wᵀ + b (PyTorch layout W[out, in]), optional ReLU.
//
// Lanes run over output features and a whole workgroup shares one tile of
// 8 rows, so every input load has a uniform address (one scalar load for
// all lanes) and the only per-lane load is one weight per input feature,
// reused by the 8 row accumulators. This is the shape that suits lavapipe,
// where per-lane loads are the expensive operation, and it keeps lanes busy
// for the few-row, wide-output layers of the IMM.

struct Params {
    rows: u32,
    inp: u32,
    outp: u32,
    relu: u32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let o = min(gid.x, p.outp - 1u);
    let r0 = wid.y * 8u;
    let wrow = o * p.inp;
    let last = p.rows - 1u;
    let x0 = min(r0, last) * p.inp;
    let x1 = min(r0 + 1u, last) * p.inp;
    let x2 = min(r0 + 2u, last) * p.inp;
    let x3 = min(r0 + 3u, last) * p.inp;
    let x4 = min(r0 + 4u, last) * p.inp;
    let x5 = min(r0 + 5u, last) * p.inp;
    let x6 = min(r0 + 6u, last) * p.inp;
    let x7 = min(r0 + 7u, last) * p.inp;
    var a0 = 0.0;
    var a1 = 0.0;
    var a2 = 0.0;
    var a3 = 0.0;
    var a4 = 0.0;
    var a5 = 0.0;
    var a6 = 0.0;
    var a7 = 0.0;
    for (var k = 0u; k < p.inp; k++) {
        let wv = w[wrow + k];
        a0 += wv * x[x0 + k];
        a1 += wv * x[x1 + k];
        a2 += wv * x[x2 + k];
        a3 += wv * x[x3 + k];
        a4 += wv * x[x4 + k];
        a5 += wv * x[x5 + k];
        a6 += wv * x[x6 + k];
        a7 += wv * x[x7 + k];
    }
    if gid.x >= p.outp {
        return;
    }
    let acc = array<f32, 8>(a0, a1, a2, a3, a4, a5, a6, a7);
    let bv = bias[o];
    for (var i = 0u; i < 8u; i++) {
        let r = r0 + i;
        if r >= p.rows {
            break;
        }
        var v = acc[i] + bv;
        if p.relu != 0u {
            v = max(v, 0.0);
        }
        y[r * p.outp + o] = v;
    }
}
