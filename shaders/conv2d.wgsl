// Dense 2D convolution, NCHW, weights W[out, in, K, K] (PyTorch layout) with
// batch-norm already folded into W and the bias; optional ReLU.
// KSIZE ∈ {1, 3} with zero padding KSIZE/2, STRIDE ∈ {1, 2}.
// Each invocation owns TPX consecutive output pixels × TCO output channels;
// a workgroup shares one channel block, so weight addresses are uniform.

override KSIZE: u32 = 3u;
override STRIDE: u32 = 1u;
const TPX: u32 = 4u;
const TCO: u32 = 8u;
const ROW_MAX: u32 = 9u; // (TPX − 1)·2 + 3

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

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let groups_x = (p.wo + TPX - 1u) / TPX;
    let g = gid.x;
    if g >= p.ho * groups_x {
        return;
    }
    let b = wid.z;
    let co0 = wid.y * TCO;
    let oy = g / groups_x;
    let ox0 = (g % groups_x) * TPX;
    let pad = i32(KSIZE / 2u);
    let ix0 = i32(ox0 * STRIDE) - pad;
    let kk = KSIZE * KSIZE;
    let co_stride = p.cin * kk;
    var wrow: array<u32, TCO>;
    for (var c = 0u; c < TCO; c++) {
        wrow[c] = min(co0 + c, p.cout - 1u) * co_stride;
    }
    var acc: array<vec4<f32>, TCO>;
    for (var ci = 0u; ci < p.cin; ci++) {
        let in_base = (b * p.cin + ci) * p.h * p.w;
        for (var ky = 0u; ky < KSIZE; ky++) {
            let iy = i32(oy * STRIDE + ky) - pad;
            let y_ok = iy >= 0 && iy < i32(p.h);
            let row_base = in_base + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w;
            var row: array<f32, ROW_MAX>;
            for (var j = 0u; j < (TPX - 1u) * STRIDE + KSIZE; j++) {
                let ix = ix0 + i32(j);
                let ok = y_ok && ix >= 0 && ix < i32(p.w);
                row[j] = select(0.0, x[row_base + u32(clamp(ix, 0, i32(p.w) - 1))], ok);
            }
            let wk = (ci * KSIZE + ky) * KSIZE;
            for (var kx = 0u; kx < KSIZE; kx++) {
                let v = vec4<f32>(row[kx], row[kx + STRIDE], row[kx + 2u * STRIDE], row[kx + 3u * STRIDE]);
                for (var c = 0u; c < TCO; c++) {
                    acc[c] += wt[wrow[c] + wk + kx] * v;
                }
            }
        }
    }
    for (var c = 0u; c < TCO; c++) {
        let co = co0 + c;
        if co >= p.cout {
            break;
        }
        let out_base = ((b * p.cout + co) * p.ho + oy) * p.wo;
        for (var j = 0u; j < TPX; j++) {
            let ox = ox0 + j;
            if ox < p.wo {
                var v = acc[c][j] + bias[co];
                if p.relu != 0u {
                    v = max(v, 0.0);
                }
                y[out_base + ox] = v;
            }
        }
    }
}
