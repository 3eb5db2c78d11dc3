//! Typed errors of the GPU runtime.

use thiserror::Error;

/// Everything that can go wrong between the host and the GPU.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No adapter matched; lists what was tried.
    #[error(
        "no GPU adapter found (tried: {tried}). Install a Vulkan driver; on Debian/Ubuntu \
         `apt-get install mesa-vulkan-drivers libvulkan1` gives the lavapipe software adapter"
    )]
    NoAdapter {
        /// Human-readable list of the adapters and filters that were tried.
        tried: String,
    },
    /// A setting (an environment variable, or the request field it fills)
    /// has a value trajtrack does not know.
    #[error("{variable}: {message}")]
    Setting {
        /// The environment variable.
        variable: &'static str,
        /// What is wrong with the value, and what is expected.
        message: String,
    },
    /// The adapter refused to create a device.
    #[error("adapter `{adapter}` refused to create a device: {source}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// wgpu's reason.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// A WGSL module failed validation or a pipeline failed to build.
    #[error("shader `{file}` entry `{entry}` failed to compile:\n{message}")]
    Shader {
        /// The `.wgsl` file under `shaders/`.
        file: &'static str,
        /// The entry point.
        entry: String,
        /// wgpu/naga's message, with the source around the error.
        message: String,
    },
    /// wgpu reported an error outside any error scope (validation, out of
    /// memory, a lost device).
    #[error("the GPU device reported an error: {0}")]
    Device(String),
    /// A buffer could not be mapped for readback.
    #[error("reading back GPU results failed: {0}")]
    Readback(String),
    /// Waiting for the device failed or timed out.
    #[error("waiting for the GPU failed: {0}")]
    Poll(#[from] wgpu::PollError),
    /// A step's fixed workgroup count, or the cap of indirect arguments
    /// (`ops::indirect::dispatch_args`), exceeds what the adapter dispatches.
    #[error("step `{step}`: {groups:?} workgroups exceed the adapter's {limit} per dimension")]
    Dispatch {
        /// The step's label.
        step: &'static str,
        /// The workgroup counts it asked for.
        groups: [u32; 3],
        /// The adapter's `max_compute_workgroups_per_dimension`.
        limit: u32,
    },
    /// A program was given data that does not fit what it was built for.
    #[error("tensor `{tensor}`: {message}")]
    Shape {
        /// The tensor's label.
        tensor: String,
        /// What did not fit.
        message: String,
    },
}
