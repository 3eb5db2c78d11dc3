//! Global max-pool over H×W: x[planes, area] → y[planes].

use super::{check_len, groups, params};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Appends `y[i] = max_k x[i·area + k]` for `planes` planes (batch × channels).
pub fn global_max_pool(
    b: &mut ProgramBuilder,
    planes: usize,
    area: usize,
    x: TensorId,
    y: TensorId,
) -> Result<(), GpuError> {
    check_len(b, x, planes * area, "max-pool input")?;
    check_len(b, y, planes, "max-pool output")?;
    let k = b.gpu().kernel(&shader!("pool.wgsl"), "global_max", &[])?;
    let p = params(&[planes as u32, area.max(1) as u32, 0, 0]);
    b.step(
        "max_pool",
        k,
        &p,
        &[x, y],
        Dispatch::Direct([groups(planes, 64), 1, 1]),
    );
    Ok(())
}

/// CPU reference of [`global_max_pool`].
pub fn global_max_pool_ref(planes: usize, area: usize, x: &[f32]) -> Vec<f64> {
    (0..planes)
        .map(|i| {
            x[i * area..(i + 1) * area]
                .iter()
                .fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64))
        })
        .collect()
}
