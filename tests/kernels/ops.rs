//! Shader-level tests: every op against its f64 CPU reference on random
//! inputs (seed printed; replay with TRAJTRACK_SEED), NaN-poisoned outputs,
//! odd sizes and batch > 1. Tolerance: relative L2 error ≤ 1e-5 (f32).

use crate::common;

use common::{assert_close, gpu, poison, rng, uniform, variant_gpu};
use trajtrack::gpu::{Gpu, GpuError, ProgramBuilder};
use trajtrack::ops::attention::{AttentionShape, View, attention, attention_ref};
use trajtrack::ops::conv2d::{Conv2dShape, TiledPlan, conv2d, conv2d_ref, pack_weights};
use trajtrack::ops::elementwise::{PER_GROUP, add, add_dispatched, add_ref};
use trajtrack::ops::indirect::{dispatch_args, dispatch_args_ref};
use trajtrack::ops::layer_norm::{layer_norm, layer_norm_ref};
use trajtrack::ops::linear::{LinearShape, linear, linear_ref};
use trajtrack::ops::pool::{global_max_pool, global_max_pool_ref};
use trajtrack::ops::softmax::{softmax, softmax_ref};
use trajtrack::ops::variant::KernelVariant;

/// Relative L2 tolerance for f32 kernels against the f64 reference.
const TOL: f64 = 1e-5;

#[test]
fn linear_matches_reference() {
    let mut r = rng("linear");
    for &(rows, inp, out, relu) in &[(1, 7, 5, false), (37, 61, 43, true), (130, 256, 512, false)] {
        let s = LinearShape {
            rows,
            inp,
            out,
            relu,
        };
        let (x, w, bias) = (
            uniform(&mut r, rows * inp),
            uniform(&mut r, out * inp),
            uniform(&mut r, out),
        );
        let mut b = ProgramBuilder::new(gpu());
        let (tx, tw, tb, ty) = (
            b.tensor("x", x.len()),
            b.tensor("w", w.len()),
            b.tensor("b", out),
            b.tensor("y", rows * out),
        );
        linear(&mut b, &s, tx, tw, tb, ty).unwrap();
        b.read_back(ty);
        let mut p = b.build().unwrap();
        p.write(tx, &x).unwrap();
        p.write(tw, &w).unwrap();
        p.write(tb, &bias).unwrap();
        p.write(ty, &poison(rows * out)).unwrap();
        p.run().unwrap();
        assert_close(
            &format!("linear {s:?}"),
            p.read(ty),
            &linear_ref(&s, &x, &w, &bias),
            TOL,
        );
    }
}

/// Runs `conv2d` of shape `s` on `gpu` (output poisoned with NaN first).
fn run_conv2d(gpu: &'static Gpu, s: &Conv2dShape, x: &[f32], wt: &[f32], bias: &[f32]) -> Vec<f32> {
    let (ho, wo) = s.out_hw();
    let packed = pack_weights(s, wt);
    let n_out = s.batch * s.cout * ho * wo;
    let mut b = ProgramBuilder::new(gpu);
    let (tx, tw, tb, ty) = (
        b.tensor("x", x.len()),
        b.tensor("w", packed.len()),
        b.tensor("b", s.cout),
        b.tensor("y", n_out),
    );
    conv2d(&mut b, s, tx, tw, tb, ty).unwrap();
    b.read_back(ty);
    let mut p = b.build().unwrap();
    p.write(tx, x).unwrap();
    p.write(tw, &packed).unwrap();
    p.write(tb, bias).unwrap();
    p.write(ty, &poison(n_out)).unwrap();
    p.run().unwrap();
    p.read::<f32>(ty).to_vec()
}

/// Both variants against the reference (TOL) and each other (TOL): odd
/// sizes, batch > 1, both kernel sizes and strides, and shapes whose tiled
/// plan splits the sum (few pixels, many input channels: up to 16 slices).
#[test]
fn conv2d_variants_match_reference() {
    let mut r = rng("conv2d");
    let cases = [
        (2, 5, 9, 11, 13, 3, 1, true),
        (3, 6, 7, 13, 9, 3, 2, false),
        (2, 17, 8, 10, 19, 1, 1, true),
        (1, 32, 16, 16, 24, 3, 2, true),
        (1, 3, 1, 1, 2, 3, 1, false),
        (1, 300, 4, 4, 40, 3, 1, true),
        (3, 129, 5, 3, 70, 3, 2, false),
        (1, 77, 2, 3, 5, 1, 1, false),
    ];
    let mut slices = Vec::new();
    for &(batch, cin, h, w, cout, ksize, stride, relu) in &cases {
        let s = Conv2dShape {
            batch,
            cin,
            h,
            w,
            cout,
            ksize,
            stride,
            relu,
        };
        slices.push(TiledPlan::for_shape(&s).slices);
        let x = uniform(&mut r, batch * cin * h * w);
        let wt = uniform(&mut r, cout * cin * ksize * ksize);
        let bias = uniform(&mut r, cout);
        let reference = conv2d_ref(&s, &x, &wt, &bias);
        let mut outs = Vec::new();
        for v in KernelVariant::ALL {
            let out = run_conv2d(variant_gpu(v), &s, &x, &wt, &bias);
            assert!(
                out.iter().all(|y| y.is_finite()),
                "conv2d {s:?}, {v}: NaN left"
            );
            assert_close(&format!("conv2d {s:?}, {v}"), &out, &reference, TOL);
            outs.push(out);
        }
        let lavapipe: Vec<f64> = outs[0].iter().map(|&y| y as f64).collect();
        assert_close(
            &format!("conv2d {s:?}, tiled vs lavapipe"),
            &outs[1],
            &lavapipe,
            TOL,
        );
    }
    for want in [1, 4, 16] {
        assert!(
            slices.contains(&want),
            "no case with {want} slices: {slices:?}"
        );
    }
}

/// The tiled plan spreads the batch-1 fuser layers of the full model over
/// many workgroups by splitting their sums, and leaves big layers unsplit.
#[test]
fn conv2d_tiled_plan_splits_small_wide_layers() {
    let shape = |batch, cin, side, cout| Conv2dShape {
        batch,
        cin,
        h: side,
        w: side,
        cout,
        ksize: 3,
        stride: 1,
        relu: true,
    };
    let deep = TiledPlan::for_shape(&shape(1, 1024, 4, 1024));
    assert_eq!((deep.quads, deep.slices), (4, 16), "{deep:?}");
    assert_eq!(deep.groups(), 64, "{deep:?}");
    let wide = TiledPlan::for_shape(&shape(64, 512, 16, 256));
    assert_eq!((wide.quads, wide.slices), (16, 1), "{wide:?}");
    assert!(wide.groups() >= 128, "{wide:?}");
    for p in [deep, wide] {
        assert!(p.quads * p.slices <= 64, "{p:?}");
    }
}

#[test]
fn conv2d_rejects_unsupported_kernels() {
    let mut b = ProgramBuilder::new(gpu());
    let t = b.tensor("t", 1000);
    let s = Conv2dShape {
        batch: 1,
        cin: 1,
        h: 4,
        w: 4,
        cout: 1,
        ksize: 5,
        stride: 1,
        relu: false,
    };
    assert!(matches!(
        conv2d(&mut b, &s, t, t, t, t),
        Err(GpuError::Shape { .. })
    ));
}

#[test]
fn global_max_pool_matches_reference() {
    let mut r = rng("max_pool");
    for &(planes, area) in &[(1, 1), (67, 13 * 11), (3 * 130, 17)] {
        let x = uniform(&mut r, planes * area);
        let mut b = ProgramBuilder::new(gpu());
        let (tx, ty) = (b.tensor("x", x.len()), b.tensor("y", planes));
        global_max_pool(&mut b, planes, area, tx, ty).unwrap();
        b.read_back(ty);
        let mut p = b.build().unwrap();
        p.write(tx, &x).unwrap();
        p.write(ty, &poison(planes)).unwrap();
        p.run().unwrap();
        assert_close(
            &format!("max-pool {planes}×{area}"),
            p.read(ty),
            &global_max_pool_ref(planes, area, &x),
            TOL,
        );
    }
}

#[test]
fn layer_norm_matches_reference() {
    let mut r = rng("layer_norm");
    for &(rows, d) in &[(1, 3), (65, 256), (3 * 5 * 12, 37)] {
        let x: Vec<f32> = uniform(&mut r, rows * d)
            .iter()
            .map(|v| v * 5.0 + 2.0)
            .collect();
        let (g, be) = (uniform(&mut r, d), uniform(&mut r, d));
        let mut b = ProgramBuilder::new(gpu());
        let (tx, tg, tb, ty) = (
            b.tensor("x", x.len()),
            b.tensor("g", d),
            b.tensor("b", d),
            b.tensor("y", x.len()),
        );
        layer_norm(&mut b, rows, d, 1e-5, tx, tg, tb, ty).unwrap();
        b.read_back(ty);
        let mut p = b.build().unwrap();
        p.write(tx, &x).unwrap();
        p.write(tg, &g).unwrap();
        p.write(tb, &be).unwrap();
        p.write(ty, &poison(x.len())).unwrap();
        p.run().unwrap();
        assert_close(
            &format!("layer-norm {rows}×{d}"),
            p.read(ty),
            &layer_norm_ref(rows, d, 1e-5, &x, &g, &be),
            TOL,
        );
    }
}

#[test]
fn softmax_matches_reference() {
    let mut r = rng("softmax");
    for &(rows, d) in &[(1, 1), (97, 12), (3, 301)] {
        // Large offsets check the max-subtraction.
        let x: Vec<f32> = uniform(&mut r, rows * d)
            .iter()
            .map(|v| v * 30.0 + 50.0)
            .collect();
        let mut b = ProgramBuilder::new(gpu());
        let (tx, ty) = (b.tensor("x", x.len()), b.tensor("y", x.len()));
        softmax(&mut b, rows, d, tx, ty).unwrap();
        b.read_back(ty);
        let mut p = b.build().unwrap();
        p.write(tx, &x).unwrap();
        p.write(ty, &poison(x.len())).unwrap();
        p.run().unwrap();
        assert_close(
            &format!("softmax {rows}×{d}"),
            p.read(ty),
            &softmax_ref(rows, d, &x),
            TOL,
        );
    }
}

#[test]
fn attention_matches_reference_dense() {
    let mut r = rng("attention");
    for &(batch, lq, lk, heads, dh) in &[(1, 1, 1, 1, 1), (5, 12, 4, 8, 32), (3, 7, 13, 3, 5)] {
        let s = AttentionShape::dense(batch, lq, lk, heads, dh);
        let e = heads * dh;
        let (q, k, v) = (
            uniform(&mut r, batch * lq * e),
            uniform(&mut r, batch * lk * e),
            uniform(&mut r, batch * lk * e),
        );
        let mut b = ProgramBuilder::new(gpu());
        let (tq, tk, tv, to) = (
            b.tensor("q", q.len()),
            b.tensor("k", k.len()),
            b.tensor("v", v.len()),
            b.tensor("o", q.len()),
        );
        attention(&mut b, &s, tq, tk, tv, to).unwrap();
        b.read_back(to);
        let mut p = b.build().unwrap();
        p.write(tq, &q).unwrap();
        p.write(tk, &k).unwrap();
        p.write(tv, &v).unwrap();
        let o0 = poison(q.len());
        p.write(to, &o0).unwrap();
        p.run().unwrap();
        assert_close(
            &format!("attention {s:?}"),
            p.read(to),
            &attention_ref(&s, &q, &k, &v, &o0),
            TOL,
        );
    }
}

#[test]
fn attention_reads_slices_of_a_fused_projection() {
    // Q, K and V are column slices of one [batch·len, 3E] tensor; O goes into
    // the second half of a [batch·len, 2E] tensor whose first half must stay.
    let mut r = rng("attention_fused");
    let (batch, len, heads, dh) = (2, 9, 4, 8);
    let e = heads * dh;
    let qkv_view = |offset| View {
        stride: 3 * e,
        offset,
    };
    let s = AttentionShape {
        batch,
        lq: len,
        lk: len,
        heads,
        head_dim: dh,
        q: qkv_view(0),
        k: qkv_view(e),
        v: qkv_view(2 * e),
        o: View {
            stride: 2 * e,
            offset: e,
        },
    };
    let qkv = uniform(&mut r, batch * len * 3 * e);
    let o0 = uniform(&mut r, batch * len * 2 * e);
    let mut b = ProgramBuilder::new(gpu());
    let (tqkv, to) = (b.tensor("qkv", qkv.len()), b.tensor("o", o0.len()));
    attention(&mut b, &s, tqkv, tqkv, tqkv, to).unwrap();
    b.read_back(to);
    let mut p = b.build().unwrap();
    p.write(tqkv, &qkv).unwrap();
    p.write(to, &o0).unwrap();
    p.run().unwrap();
    assert_close(
        "fused attention",
        p.read(to),
        &attention_ref(&s, &qkv, &qkv, &qkv, &o0),
        TOL,
    );
}

#[test]
fn add_matches_reference() {
    let mut r = rng("add");
    for &(n, relu) in &[(1, false), (1000, true), (3 * 4099, false)] {
        let (a, c) = (uniform(&mut r, n), uniform(&mut r, n));
        let mut b = ProgramBuilder::new(gpu());
        let (ta, tc, ty) = (b.tensor("a", n), b.tensor("b", n), b.tensor("y", n));
        add(&mut b, n, relu, ta, tc, ty).unwrap();
        b.read_back(ty);
        let mut p = b.build().unwrap();
        p.write(ta, &a).unwrap();
        p.write(tc, &c).unwrap();
        p.write(ty, &poison(n)).unwrap();
        p.run().unwrap();
        assert_close(
            &format!("add n={n} relu={relu}"),
            p.read(ty),
            &add_ref(relu, &a, &c),
            TOL,
        );
    }
}

#[test]
fn indirect_dispatch_follows_a_gpu_count() {
    // The count is written to the GPU, never seen by the host when recording:
    // the add must cover exactly ceil(count/64)·64 elements and leave the rest poisoned.
    let mut r = rng("indirect");
    let cap = 1000;
    let (a, c) = (uniform(&mut r, cap), uniform(&mut r, cap));
    let mut b = ProgramBuilder::new(gpu());
    let (ta, tc, ty) = (b.tensor("a", cap), b.tensor("b", cap), b.tensor("y", cap));
    let (count, args) = (b.tensor("count", 1), b.tensor("args", 3));
    let dispatch = dispatch_args(&mut b, count, args, PER_GROUP, cap.div_ceil(PER_GROUP)).unwrap();
    add_dispatched(&mut b, cap, false, ta, tc, ty, dispatch).unwrap();
    b.read_back(ty);
    b.read_back(args);
    let mut p = b.build().unwrap();
    p.write(ta, &a).unwrap();
    p.write(tc, &c).unwrap();
    let reference = add_ref(false, &a, &c);
    for n in [0u32, 1, 130, 999, 5000] {
        p.write(count, &[n]).unwrap();
        p.write(ty, &poison(cap)).unwrap();
        p.run().unwrap();
        let groups = dispatch_args_ref(n, PER_GROUP, cap.div_ceil(PER_GROUP));
        assert_eq!(p.read::<u32>(args), &[groups, 1, 1], "args for count {n}");
        let covered = (groups as usize * PER_GROUP).min(cap);
        let y = p.read::<f32>(ty);
        assert_close(
            &format!("indirect add, count {n}"),
            &y[..covered],
            &reference[..covered],
            TOL,
        );
        assert!(
            y[covered..].iter().all(|v| v.is_nan()),
            "count {n}: elements past {covered} were written"
        );
    }
}

#[test]
fn one_program_chains_steps_in_one_pass() {
    // linear → layer-norm → add(+ReLU) recorded into one pass and submitted once;
    // the intermediate tensors never visit the host.
    let mut r = rng("chain");
    let s = LinearShape {
        rows: 19,
        inp: 23,
        out: 29,
        relu: true,
    };
    let (x, w, bias) = (
        uniform(&mut r, 19 * 23),
        uniform(&mut r, 29 * 23),
        uniform(&mut r, 29),
    );
    let (g, be, res) = (
        uniform(&mut r, 29),
        uniform(&mut r, 29),
        uniform(&mut r, 19 * 29),
    );
    let mut b = ProgramBuilder::new(gpu());
    let (tx, tw, tb) = (
        b.tensor("x", x.len()),
        b.tensor("w", w.len()),
        b.tensor("b", 29),
    );
    let (tg, tbe, tres) = (
        b.tensor("g", 29),
        b.tensor("be", 29),
        b.tensor("res", res.len()),
    );
    let (t1, t2, ty) = (
        b.tensor("h1", res.len()),
        b.tensor("h2", res.len()),
        b.tensor("y", res.len()),
    );
    b.scope(Some("block"));
    linear(&mut b, &s, tx, tw, tb, t1).unwrap();
    layer_norm(&mut b, 19, 29, 1e-5, t1, tg, tbe, t2).unwrap();
    add(&mut b, res.len(), true, t2, tres, ty).unwrap();
    b.read_back(ty);
    let mut p = b.build().unwrap();
    for (t, d) in [
        (tx, &x),
        (tw, &w),
        (tb, &bias),
        (tg, &g),
        (tbe, &be),
        (tres, &res),
    ] {
        p.write(t, d).unwrap();
    }
    p.write(ty, &poison(res.len())).unwrap();
    p.run().unwrap();
    let h1: Vec<f32> = linear_ref(&s, &x, &w, &bias)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let h2: Vec<f32> = layer_norm_ref(19, 29, 1e-5, &h1, &g, &be)
        .iter()
        .map(|&v| v as f32)
        .collect();
    assert_close("chain", p.read(ty), &add_ref(true, &h2, &res), 1e-5);
    assert_eq!(p.dispatch_count(), 3);
    if let Some(profile) = p.profile() {
        assert_eq!(
            profile.passes.len(),
            1,
            "all steps are in scope `block`: {profile:?}"
        );
        assert_eq!(profile.passes[0].0, "block");
    }
}

#[test]
fn wrong_sizes_are_typed_errors() {
    let mut b = ProgramBuilder::new(gpu());
    let (small, big) = (b.tensor("small", 3), b.tensor("big", 100));
    let s = LinearShape {
        rows: 2,
        inp: 4,
        out: 5,
        relu: false,
    };
    match linear(&mut b, &s, small, big, big, big) {
        Err(GpuError::Shape { tensor, .. }) => assert_eq!(tensor, "small"),
        other => panic!("expected a shape error, got {other:?}"),
    }
    let mut b = ProgramBuilder::new(gpu());
    let t = b.tensor("t", 2);
    let prog = b.build().unwrap();
    assert!(matches!(
        prog.write(t, &[1.0f32, 2.0, 3.0]),
        Err(GpuError::Shape { .. })
    ));
}

#[test]
fn constants_are_uploaded_when_the_program_is_built() {
    let mut r = rng("constant");
    let (a, c) = (uniform(&mut r, 777), uniform(&mut r, 777));
    let mut b = ProgramBuilder::new(gpu());
    let (ta, tc, ty) = (b.constant("a", &a), b.constant("c", &c), b.tensor("y", 777));
    assert_eq!(b.len(ta), 777);
    add(&mut b, 777, false, ta, tc, ty).unwrap();
    b.read_back(ty);
    let mut p = b.build().unwrap();
    p.write(ty, &poison(777)).unwrap();
    p.run().unwrap();
    assert_close("add of constants", p.read(ty), &add_ref(false, &a, &c), TOL);
}
