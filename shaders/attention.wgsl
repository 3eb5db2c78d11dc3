// Scaled-dot-product multi-head attention without a mask:
// O[b, i, h·DH + e] = Σ_j softmax_j(scale · Q[b,i,h]·K[b,j,h]) · V[b, j, h·DH + e].
// Q, K, V and O are row-major with their own row strides and column offsets,
// so they may be slices of one fused projection. One invocation per (b, i, h),
// with an online (streaming) softmax over the keys.

// MAX_HEAD_DIM (the largest DH) comes from the prelude (ops::PRELUDE).
override DH: u32 = 32u;

struct Params {
    batch: u32,
    lq: u32,
    lk: u32,
    heads: u32,
    q_stride: u32,
    k_stride: u32,
    v_stride: u32,
    o_stride: u32,
    q_off: u32,
    k_off: u32,
    v_off: u32,
    o_off: u32,
    scale: f32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read_write> o: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = gid.x;
    if t >= p.batch * p.lq * p.heads {
        return;
    }
    let h = t % p.heads;
    let i = (t / p.heads) % p.lq;
    let b = t / (p.heads * p.lq);
    let q_base = (b * p.lq + i) * p.q_stride + p.q_off + h * DH;
    var qv: array<f32, MAX_HEAD_DIM>;
    for (var e = 0u; e < DH; e++) {
        qv[e] = q[q_base + e] * p.scale;
    }
    var acc: array<f32, MAX_HEAD_DIM>;
    var m = -3.4028235e38;
    var l = 0.0;
    for (var j = 0u; j < p.lk; j++) {
        let k_base = (b * p.lk + j) * p.k_stride + p.k_off + h * DH;
        var s = 0.0;
        for (var e = 0u; e < DH; e++) {
            s += qv[e] * k[k_base + e];
        }
        let m_new = max(m, s);
        let corr = exp(m - m_new);
        let pj = exp(s - m_new);
        l = l * corr + pj;
        let v_base = (b * p.lk + j) * p.v_stride + p.v_off + h * DH;
        for (var e = 0u; e < DH; e++) {
            acc[e] = acc[e] * corr + pj * v[v_base + e];
        }
        m = m_new;
    }
    let o_base = (b * p.lq + i) * p.o_stride + p.o_off + h * DH;
    let inv = 1.0 / l;
    for (var e = 0u; e < DH; e++) {
        o[o_base + e] = acc[e] * inv;
    }
}
