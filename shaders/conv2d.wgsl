// Dense 2D convolution, NCHW activations, weights packed as [cin, K, K, cout4]
// (see conv2d::pack_weights; cout rounded up to a multiple of 4 with zeros),
// batch-norm folded into W and the bias; optional ReLU.
// Entry `conv3x3`: 3×3, zero padding 1, STRIDE 1 or 2. Entry `conv1x1`.
//
// Register blocking for lavapipe, where every loop iteration and every
// per-lane load is costly: a lane owns 4 output channels (one vec4 of
// weights per tap) × 4 consecutive output pixels; all lanes of a workgroup
// share the pixel tile, so activation loads have uniform addresses. The tap
// loops are written out so each input channel is one iteration of 36 vec4 FMAs.

override STRIDE: u32 = 1u;
// Lanes per workgroup: enough for the output channels, at least one SIMD row.
override LANES: u32 = 64u;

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
@group(0) @binding(2) var<storage, read> wt: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

// Input value at column ix of the row starting at `base`, zero outside.
fn tap(base: u32, ix: i32, row_ok: bool) -> f32 {
    let ok = row_ok && ix >= 0 && ix < i32(p.w);
    return select(0.0, x[base + u32(clamp(ix, 0, i32(p.w) - 1))], ok);
}

// Writes the 4 channels × 4 pixels of one lane, with bias and optional ReLU.
fn store(b: u32, c4: u32, oy: u32, ox0: u32, acc: array<vec4<f32>, 4>) {
    for (var c = 0u; c < 4u; c++) {
        let co = c4 * 4u + c;
        if co >= p.cout {
            return;
        }
        let out_base = ((b * p.cout + co) * p.ho + oy) * p.wo;
        for (var j = 0u; j < 4u; j++) {
            if ox0 + j < p.wo {
                var v = acc[j][c] + bias[co];
                if p.relu != 0u {
                    v = max(v, 0.0);
                }
                y[out_base + ox0 + j] = v;
            }
        }
    }
}

@compute @workgroup_size(LANES)
fn conv3x3(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let cout4 = (p.cout + 3u) / 4u;
    let c4 = min(gid.x, cout4 - 1u);
    let tiles_x = (p.wo + 3u) / 4u;
    let oy = wid.y / tiles_x;
    let ox0 = (wid.y % tiles_x) * 4u;
    let b = wid.z;
    let ix = i32(ox0 * STRIDE) - 1;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin; ci++) {
        let plane = (b * p.cin + ci) * p.h * p.w;
        let wbase = ci * 9u * cout4 + c4;
        let iy0 = i32(oy * STRIDE + 0u) - 1;
        let ok0 = iy0 >= 0 && iy0 < i32(p.h);
        let r0 = plane + u32(clamp(iy0, 0, i32(p.h) - 1)) * p.w;
        let t0_0 = tap(r0, ix + 0, ok0);
        let t0_1 = tap(r0, ix + 1, ok0);
        let t0_2 = tap(r0, ix + 2, ok0);
        let t0_3 = tap(r0, ix + 3, ok0);
        let t0_4 = tap(r0, ix + 4, ok0);
        let t0_5 = tap(r0, ix + 5, ok0);
        let t0_6 = tap(r0, ix + 6, ok0);
        let t0_7 = tap(r0, ix + 7, ok0);
        let t0_8 = tap(r0, ix + 8, ok0);
        let w00 = wt[wbase + 0u * cout4];
        a0 += w00 * select(t0_0, t0_0, STRIDE == 2u);
        a1 += w00 * select(t0_1, t0_2, STRIDE == 2u);
        a2 += w00 * select(t0_2, t0_4, STRIDE == 2u);
        a3 += w00 * select(t0_3, t0_6, STRIDE == 2u);
        let w01 = wt[wbase + 1u * cout4];
        a0 += w01 * select(t0_1, t0_1, STRIDE == 2u);
        a1 += w01 * select(t0_2, t0_3, STRIDE == 2u);
        a2 += w01 * select(t0_3, t0_5, STRIDE == 2u);
        a3 += w01 * select(t0_4, t0_7, STRIDE == 2u);
        let w02 = wt[wbase + 2u * cout4];
        a0 += w02 * select(t0_2, t0_2, STRIDE == 2u);
        a1 += w02 * select(t0_3, t0_4, STRIDE == 2u);
        a2 += w02 * select(t0_4, t0_6, STRIDE == 2u);
        a3 += w02 * select(t0_5, t0_8, STRIDE == 2u);
        let iy1 = i32(oy * STRIDE + 1u) - 1;
        let ok1 = iy1 >= 0 && iy1 < i32(p.h);
        let r1 = plane + u32(clamp(iy1, 0, i32(p.h) - 1)) * p.w;
        let t1_0 = tap(r1, ix + 0, ok1);
        let t1_1 = tap(r1, ix + 1, ok1);
        let t1_2 = tap(r1, ix + 2, ok1);
        let t1_3 = tap(r1, ix + 3, ok1);
        let t1_4 = tap(r1, ix + 4, ok1);
        let t1_5 = tap(r1, ix + 5, ok1);
        let t1_6 = tap(r1, ix + 6, ok1);
        let t1_7 = tap(r1, ix + 7, ok1);
        let t1_8 = tap(r1, ix + 8, ok1);
        let w10 = wt[wbase + 3u * cout4];
        a0 += w10 * select(t1_0, t1_0, STRIDE == 2u);
        a1 += w10 * select(t1_1, t1_2, STRIDE == 2u);
        a2 += w10 * select(t1_2, t1_4, STRIDE == 2u);
        a3 += w10 * select(t1_3, t1_6, STRIDE == 2u);
        let w11 = wt[wbase + 4u * cout4];
        a0 += w11 * select(t1_1, t1_1, STRIDE == 2u);
        a1 += w11 * select(t1_2, t1_3, STRIDE == 2u);
        a2 += w11 * select(t1_3, t1_5, STRIDE == 2u);
        a3 += w11 * select(t1_4, t1_7, STRIDE == 2u);
        let w12 = wt[wbase + 5u * cout4];
        a0 += w12 * select(t1_2, t1_2, STRIDE == 2u);
        a1 += w12 * select(t1_3, t1_4, STRIDE == 2u);
        a2 += w12 * select(t1_4, t1_6, STRIDE == 2u);
        a3 += w12 * select(t1_5, t1_8, STRIDE == 2u);
        let iy2 = i32(oy * STRIDE + 2u) - 1;
        let ok2 = iy2 >= 0 && iy2 < i32(p.h);
        let r2 = plane + u32(clamp(iy2, 0, i32(p.h) - 1)) * p.w;
        let t2_0 = tap(r2, ix + 0, ok2);
        let t2_1 = tap(r2, ix + 1, ok2);
        let t2_2 = tap(r2, ix + 2, ok2);
        let t2_3 = tap(r2, ix + 3, ok2);
        let t2_4 = tap(r2, ix + 4, ok2);
        let t2_5 = tap(r2, ix + 5, ok2);
        let t2_6 = tap(r2, ix + 6, ok2);
        let t2_7 = tap(r2, ix + 7, ok2);
        let t2_8 = tap(r2, ix + 8, ok2);
        let w20 = wt[wbase + 6u * cout4];
        a0 += w20 * select(t2_0, t2_0, STRIDE == 2u);
        a1 += w20 * select(t2_1, t2_2, STRIDE == 2u);
        a2 += w20 * select(t2_2, t2_4, STRIDE == 2u);
        a3 += w20 * select(t2_3, t2_6, STRIDE == 2u);
        let w21 = wt[wbase + 7u * cout4];
        a0 += w21 * select(t2_1, t2_1, STRIDE == 2u);
        a1 += w21 * select(t2_2, t2_3, STRIDE == 2u);
        a2 += w21 * select(t2_3, t2_5, STRIDE == 2u);
        a3 += w21 * select(t2_4, t2_7, STRIDE == 2u);
        let w22 = wt[wbase + 8u * cout4];
        a0 += w22 * select(t2_2, t2_2, STRIDE == 2u);
        a1 += w22 * select(t2_3, t2_4, STRIDE == 2u);
        a2 += w22 * select(t2_4, t2_6, STRIDE == 2u);
        a3 += w22 * select(t2_5, t2_8, STRIDE == 2u);
    }
    if gid.x < cout4 {
        store(b, c4, oy, ox0, array<vec4<f32>, 4>(a0, a1, a2, a3));
    }
}

@compute @workgroup_size(LANES)
fn conv1x1(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let cout4 = (p.cout + 3u) / 4u;
    let c4 = min(gid.x, cout4 - 1u);
    let tiles_x = (p.wo + 3u) / 4u;
    let oy = wid.y / tiles_x;
    let ox0 = (wid.y % tiles_x) * 4u;
    let b = wid.z;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin; ci++) {
        let r = ((b * p.cin + ci) * p.h + oy) * p.w;
        let wv = wt[ci * cout4 + c4];
        a0 += wv * tap(r, i32(ox0 + 0u), true);
        a1 += wv * tap(r, i32(ox0 + 1u), true);
        a2 += wv * tap(r, i32(ox0 + 2u), true);
        a3 += wv * tap(r, i32(ox0 + 3u), true);
    }
    if gid.x < cout4 {
        store(b, c4, oy, ox0, array<vec4<f32>, 4>(a0, a1, a2, a3));
    }
}
