//! Kernel and GPU-runtime tests, one test binary: every op and sparse op
//! against its CPU reference, the generated conv2d shader, the kernel
//! contract checked with naga, the device context and the `WGPU_*`
//! environment. Each module was its own test crate; they are one binary so
//! that CI links and compiles the shared code once (tests/README.md).

#[path = "../common/mod.rs"]
mod common;

mod conv2d_wgsl;
mod dispatch_count;
mod gpu_environment;
mod gpu_runtime;
mod kernel_contract;
mod kernel_variants;
mod ops;
mod sparse_ops;
mod sweep_ops;
