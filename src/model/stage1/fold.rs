//! Folding eval-mode batch-norm into the preceding conv or linear layer
//! (docs/stage1.md §8.3).

/// Eval-mode batch-norm parameters of C channels.
#[derive(Clone, Debug)]
pub struct BatchNorm {
    /// γ.
    pub weight: Vec<f32>,
    /// β.
    pub bias: Vec<f32>,
    /// μ.
    pub running_mean: Vec<f32>,
    /// σ².
    pub running_var: Vec<f32>,
}

/// Folds `bn` (with `eps`) into weights whose output channel is the leading
/// dimension (every layout Stage 1 stores), returning (W′, b′):
/// s = γ/√(σ² + ε), W′[o, …] = s_o·W[o, …], b′ = s·(b − μ) + β.
/// Computed in f64, stored in f32.
pub fn fold_batch_norm(
    w: &[f32],
    bias: Option<&[f32]>,
    bn: &BatchNorm,
    eps: f64,
) -> (Vec<f32>, Vec<f32>) {
    let c = bn.weight.len();
    let per = w.len() / c;
    let mut w2 = Vec::with_capacity(w.len());
    let mut b2 = Vec::with_capacity(c);
    for o in 0..c {
        let s = bn.weight[o] as f64 / (bn.running_var[o] as f64 + eps).sqrt();
        w2.extend(
            w[o * per..(o + 1) * per]
                .iter()
                .map(|&v| (v as f64 * s) as f32),
        );
        let b = bias.map_or(0.0, |b| b[o] as f64);
        b2.push((s * (b - bn.running_mean[o] as f64) + bn.bias[o] as f64) as f32);
    }
    (w2, b2)
}
