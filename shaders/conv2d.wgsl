// Dense 2D convolution, NCHW activations, weights packed as [cin, K, K, cout]
// (see conv2d::pack_weights) with batch-norm folded into W and the bias;
// optional ReLU. KSIZE ∈ {1, 3} with zero padding KSIZE/2, STRIDE ∈ {1, 2}.
//
// Lanes run over output channels and a whole workgroup shares one tile of 8
// consecutive output pixels, so every activation load has a uniform address
// (one scalar load broadcast to all lanes) and the only per-lane load is one
// contiguous weight per tap, reused for the 8 register accumulators. This is
// the register-blocked shape that suits lavapipe, where per-lane gathers and
// workgroup barriers are the expensive operations.

override KSIZE: u32 = 3u;
override STRIDE: u32 = 1u;

struct Params {
    batch: u32,
    cin: u32,
    h: u32,
    w: u32,
    cout: u32,
    ho: u32,
    wo: u32,
    relu: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

// Input value at column ix of the row starting at `base`, zero outside.
fn tap(base: u32, ix: i32, row_ok: bool) -> f32 {
    let ok = row_ok && ix >= 0 && ix < i32(p.w);
    return select(0.0, x[base + u32(clamp(ix, 0, i32(p.w) - 1))], ok);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let co = min(gid.x, p.cout - 1u);
    let tiles_x = (p.wo + 7u) / 8u;
    let oy = wid.y / tiles_x;
    let ox0 = (wid.y % tiles_x) * 8u;
    let b = wid.z;
    let pad = i32(KSIZE / 2u);
    let s = i32(STRIDE);
    var a0 = 0.0;
    var a1 = 0.0;
    var a2 = 0.0;
    var a3 = 0.0;
    var a4 = 0.0;
    var a5 = 0.0;
    var a6 = 0.0;
    var a7 = 0.0;
    for (var ci = 0u; ci < p.cin; ci++) {
        let plane = (b * p.cin + ci) * p.h * p.w;
        for (var ky = 0u; ky < KSIZE; ky++) {
            let iy = i32(oy * STRIDE + ky) - pad;
            let row_ok = iy >= 0 && iy < i32(p.h);
            let base = plane + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w;
            for (var kx = 0u; kx < KSIZE; kx++) {
                let wv = wt[((ci * KSIZE + ky) * KSIZE + kx) * p.cout + co];
                let ix = i32(ox0 * STRIDE + kx) - pad;
                a0 += wv * tap(base, ix, row_ok);
                a1 += wv * tap(base, ix + s, row_ok);
                a2 += wv * tap(base, ix + 2 * s, row_ok);
                a3 += wv * tap(base, ix + 3 * s, row_ok);
                a4 += wv * tap(base, ix + 4 * s, row_ok);
                a5 += wv * tap(base, ix + 5 * s, row_ok);
                a6 += wv * tap(base, ix + 6 * s, row_ok);
                a7 += wv * tap(base, ix + 7 * s, row_ok);
            }
        }
    }
    if gid.x >= p.cout {
        return;
    }
    let out_base = ((b * p.cout + co) * p.ho + oy) * p.wo;
    let bv = bias[co];
    let acc = array<f32, 8>(a0, a1, a2, a3, a4, a5, a6, a7);
    for (var j = 0u; j < 8u; j++) {
        let ox = ox0 + j;
        if ox < p.wo {
            var v = acc[j] + bv;
            if p.relu != 0u {
                v = max(v, 0.0);
            }
            y[out_base + ox] = v;
        }
    }
}
