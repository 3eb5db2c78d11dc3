//! The GPU runtime: device context, shaders, programs and profiling.
//!
//! Modelled on ratchet's executable: a [`Program`] is compiled once (buffers
//! at their maximum size, pipelines, bind groups, one parameter buffer holding
//! every step's parameters), then each run records one command encoder with
//! one compute pass, submits once and reads back once. The parameters sit in a
//! read-only storage buffer rather than a uniform one (see [`ProgramBuilder::build`]
//! for the lavapipe behaviour that rules out uniforms).

mod device;
mod error;
mod profile;
mod program;
mod shader;

pub use device::{
    ADAPTER_ENV, AdapterRequest, Gpu, IMM_WEIGHTS_ENV, KERNELS_ENV, PROFILE_ENV,
    instance_descriptor,
};
pub use error::GpuError;
pub use profile::{Profile, host_rss_bytes};
pub use program::{Dispatch, DispatchCounts, Program, ProgramBuilder, RunTimes, TensorId};
pub use shader::{Shader, WgslConst};
