//! The float32 threshold grids of Success and Precision (docs/data-and-metrics.md §2.3).

/// Number of thresholds in each grid.
pub const NUM_THRESHOLDS: usize = 21;

/// `torch.linspace(start, end, 21)` in float32, reproduced bit-exactly:
/// step = (end − start)/20; value i is start + step·i for i < 10 and
/// end − step·(20 − i) for i ≥ 10, every operation rounded to f32.
fn torch_linspace_f32(start: f32, end: f32) -> [f32; NUM_THRESHOLDS] {
    let steps = NUM_THRESHOLDS;
    let step = (end - start) / (steps - 1) as f32;
    let halfway = steps / 2;
    std::array::from_fn(|i| {
        if i < halfway {
            start + step * i as f32
        } else {
            end - step * (steps - 1 - i) as f32
        }
    })
}

/// Success IoU thresholds τ = linspace(0, 1, 21).
pub fn success_thresholds() -> [f32; NUM_THRESHOLDS] {
    torch_linspace_f32(0.0, 1.0)
}

/// Precision distance thresholds δ = linspace(0, 2, 21) metres.
pub fn precision_thresholds() -> [f32; NUM_THRESHOLDS] {
    torch_linspace_f32(0.0, 2.0)
}
