//! Success/Precision: threshold bits, the docs/data-and-metrics.md §8.9 pooling example, a
//! hand-computed case, the tie quirk and the frame-weighted mean.

use trajtrack::eval::{
    CategoryScore, SuccessPrecision, frame_weighted_mean, precision_thresholds, success_thresholds,
};

#[test]
fn thresholds_match_torch_linspace_bits() {
    let t = success_thresholds();
    let d = precision_thresholds();
    assert_eq!((t[0], t[20], d[0], d[20]), (0.0, 1.0, 0.0, 2.0));
    assert_eq!(f64::from(t[9]), 0.45000001788139343);
    assert_eq!(f64::from(t[14]), 0.699999988079071);
    assert_eq!(f64::from(d[9]), 0.9000000357627869);
    // The upper half is computed from the end: τ₁₀ = 1 − 0.05·10 in f32.
    assert_eq!(t[10], 1.0f32 - 0.05f32 * 10.0);
    assert!(t.windows(2).all(|w| w[0] < w[1]));
}

fn spec_example(frame0_iou: f64) -> SuccessPrecision {
    let mut acc = SuccessPrecision::new();
    for (iou, d) in [(frame0_iou, 0.0), (0.72, 0.15), (0.43, 0.93)] {
        acc.add(iou, d);
    }
    for (iou, d) in [(frame0_iou, 0.0), (0.06, 2.5)] {
        acc.add(iou, d);
    }
    acc
}

#[test]
fn spec_vector_9_pooled_over_tracklets() {
    let acc = spec_example(1.0);
    assert_eq!(acc.frames(), 5);
    let s = acc.success_curve();
    let mut want_s = [0.0; 21];
    want_s[0] = 1.0;
    want_s[1] = 1.0;
    want_s[2..=8].fill(0.8);
    want_s[9..=14].fill(0.6);
    want_s[15..=20].fill(0.4);
    assert_eq!(s, want_s);
    let p = acc.precision_curve();
    let mut want_p = [0.0; 21];
    want_p[0] = 0.4;
    want_p[1] = 0.4;
    want_p[2..=9].fill(0.6);
    want_p[10..=20].fill(0.8);
    assert_eq!(p, want_p);
    // Exact trapezoid in f64 on f32 grids: within 1e-5 of 64.5 and 69.0.
    assert!((acc.success() - 64.5).abs() < 1e-5, "{}", acc.success());
    assert!((acc.precision() - 69.0).abs() < 1e-5, "{}", acc.precision());
    let score = CategoryScore::of("Car", &acc);
    assert_eq!(score.formatted(), "64.50 / 69.00");
}

#[test]
fn spec_vector_9_tie_quirk_at_tau_one() {
    let acc = spec_example(1.0 - f64::EPSILON);
    // Two tracklets lose τ₂₀: 2 · 2.5/5 = 1 point.
    assert!((acc.success() - 63.5).abs() < 1e-5, "{}", acc.success());
}

#[test]
fn hand_computed_two_frames() {
    // Frame A: IoU 0.5, d 0.5; frame B: IoU 0, d 3.
    // τ: A passes τ₀..τ₁₀ (0.5 = τ₁₀ exactly), B passes τ₀ only.
    //   s = [1, 0.5 ×10, 0 ×10] → trapz = 0.05·(Σ − (s₀+s₂₀)/2) = 0.05·(6 − 0.5) = 0.275.
    // δ: A passes δᵢ ≥ 0.5, i.e. i ≥ 5 (δ₅ = 0.5 exactly as f32 → 0.5); B never.
    //   p = [0 ×5, 0.5 ×16] → trapz = 0.1·(8 − 0.25) = 0.775, /2 → 0.3875.
    let mut acc = SuccessPrecision::new();
    acc.add(0.5, 0.5);
    acc.add(0.0, 3.0);
    assert!((acc.success() - 27.5).abs() < 1e-5, "{}", acc.success());
    assert!(
        (acc.precision() - 38.75).abs() < 1e-5,
        "{}",
        acc.precision()
    );
}

#[test]
fn merge_equals_one_pass_and_nan_passes_nothing() {
    let mut a = SuccessPrecision::new();
    let mut b = SuccessPrecision::new();
    let mut all = SuccessPrecision::new();
    for (i, (iou, d)) in [(0.9, 0.1), (0.3, 1.2), (f64::NAN, f64::NAN), (0.7, 0.4)]
        .into_iter()
        .enumerate()
    {
        if i % 2 == 0 {
            a.add(iou, d)
        } else {
            b.add(iou, d)
        }
        all.add(iou, d);
    }
    a.merge(&b);
    assert_eq!(a, all);
    let mut nan = SuccessPrecision::new();
    nan.add(f64::NAN, f64::NAN);
    assert_eq!(nan.success(), 0.0);
    assert_eq!(nan.precision(), 0.0);
    assert_eq!(SuccessPrecision::new().success(), 0.0);
}

#[test]
fn mean_is_frame_weighted() {
    let scores = [
        CategoryScore {
            name: "Car".into(),
            frames: 300,
            success: 60.0,
            precision: 70.0,
        },
        CategoryScore {
            name: "Bus".into(),
            frames: 100,
            success: 20.0,
            precision: 30.0,
        },
    ];
    let mean = frame_weighted_mean(&scores).unwrap();
    assert_eq!(mean.frames, 400);
    assert!((mean.success - 50.0).abs() < 1e-12);
    assert!((mean.precision - 60.0).abs() < 1e-12);
    assert!(frame_weighted_mean(&[]).is_none());
}
