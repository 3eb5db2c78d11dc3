//! Global max-pool over H×W: `x[planes, area]` → `y[planes]`.

use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

wgsl_struct! {
    /// Parameters of `pool.wgsl`.
    pub struct PoolParams as "Params" {
        /// Planes (batch × channels).
        pub planes: u32,
        /// Elements per plane (≥ 1).
        pub area: u32,
    }
}

/// `pool.wgsl`'s entry point.
pub const GLOBAL_MAX: Kernel<PoolParams, 2> = Kernel::new(
    shader!("pool.wgsl", super::PRELUDE),
    "global_max",
    ["x", "y"],
);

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
    let p = PoolParams {
        planes: planes as u32,
        area: area.max(1) as u32,
    };
    let grid = Dispatch::Direct([groups(planes, 64), 1, 1]);
    GLOBAL_MAX.step(b, "max_pool", &[], &p, [x, y], grid)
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
