//! The device context: adapter choice, device creation and limits.

use super::GpuError;
use crate::ops::variant::{FAMILIES, KernelChoice, KernelVariant, WeightFormat};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Environment variable that overrides the adapter choice.
///
/// Its value is a case-insensitive substring of the adapter name (for example
/// `llvmpipe` or `NVIDIA`). `WGPU_BACKEND` (wgpu's own variable) narrows the
/// backends, e.g. `WGPU_BACKEND=vulkan`; the other `WGPU_*` instance
/// settings reach the instance too (see [`instance_descriptor`]).
pub const ADAPTER_ENV: &str = "TRAJTRACK_ADAPTER";

/// Environment variable that turns GPU timestamps on
/// ([`AdapterRequest::profile`]): any value but "0" or empty.
pub const PROFILE_ENV: &str = "TRAJTRACK_PROFILE";

/// Environment variable that forces the kernel variant
/// ([`AdapterRequest::kernels`]): `lavapipe` or `tiled`; unset or empty
/// chooses by the adapter's device type. Another value makes [`Gpu::new`]
/// fail with [`GpuError::Setting`].
pub const KERNELS_ENV: &str = "TRAJTRACK_KERNELS";

/// Environment variable that forces how the fused IMM stores its weights
/// ([`AdapterRequest::imm_weights`]): `f32` or `f16`; unset or empty
/// chooses by the adapter's features ([`WeightFormat::for_features`]).
/// Another value makes [`Gpu::new`] fail with [`GpuError::Setting`].
pub const IMM_WEIGHTS_ENV: &str = "TRAJTRACK_IMM_WEIGHTS";

/// The instance settings for `backends`: wgpu's defaults for this build,
/// less wgpu's indirect-dispatch validation where it is safe to skip (see
/// below), with wgpu's environment variables applied last, so they win: the
/// instance flags (`WGPU_VALIDATION`, `WGPU_DEBUG`,
/// `WGPU_GPU_BASED_VALIDATION`, `WGPU_VALIDATION_INDIRECT_CALL`,
/// `WGPU_DISCARD_HAL_LABELS`, `WGPU_ALLOW_UNDERLYING_NONCOMPLIANT_ADAPTER`,
/// `WGPU_STRICT_WEBGPU_COMPLIANCE`: "0" clears a flag, any other value sets
/// it) and the backend options (e.g. `WGPU_DX12_COMPILER`,
/// `WGPU_GL_FENCE_BEHAVIOR`).
///
/// # Indirect-dispatch validation
///
/// Under `InstanceFlags::VALIDATION_INDIRECT_CALL` (on in every wgpu
/// build) wgpu runs one compute dispatch of its own before every indirect
/// dispatch: it copies the three workgroup counts and turns the dispatch
/// into a no-op when one exceeds `max_compute_workgroups_per_dimension`
/// (exceeding it is undefined behaviour without the check). A tracker frame
/// holds 32 indirect dispatches among its 431 (`Program::counts`), so the
/// check adds 32 dispatches and as many pipeline switches.
///
/// It is skipped (the flag cleared) unless `backends` includes DX12 and this
/// build has the DX12 backend (Windows), because
/// every indirect argument trajtrack dispatches from is written by
/// `ops::indirect::dispatch_args` (`shaders/indirect.wgsl`), whose x count
/// is `min(⌈count / per_group⌉, max_groups)` for any u32 count (no
/// overflow) and y = z = 1, with `max_groups` checked on the host against
/// the device's limit when the step is recorded; nothing else writes those
/// buffers. The check could not fire.
///
/// On DX12 it stays: there wgpu's check is also what fills
/// `@builtin(num_workgroups)` for an indirect dispatch (0 without it), and
/// the sparse conv's tile loop strides by it. Whichever way the flag ends
/// up, `WGPU_VALIDATION_INDIRECT_CALL` decides last, and
/// [`Gpu::instance_flags`] says what the device runs under.
///
/// Without the check wgpu also no longer caps the adapter's buffer and
/// binding sizes at 4 GiB; trajtrack's tensors stay far below that.
pub fn instance_descriptor(backends: wgpu::Backends) -> wgpu::InstanceDescriptor {
    let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle();
    let usable = backends & wgpu::Instance::enabled_backend_features();
    if !usable.contains(wgpu::Backends::DX12) {
        descriptor
            .flags
            .remove(wgpu::InstanceFlags::VALIDATION_INDIRECT_CALL);
    }
    wgpu::InstanceDescriptor {
        backends,
        ..descriptor.with_env()
    }
}

/// How to choose an adapter and what the device writes besides the work.
#[derive(Clone, Debug, Default)]
pub struct AdapterRequest {
    /// Case-insensitive substring the adapter name must contain.
    pub name_contains: Option<String>,
    /// Backends to consider; `None` means Vulkan, Metal and DX12 (`WGPU_BACKEND` overrides).
    pub backends: Option<wgpu::Backends>,
    /// Whether programs on this device write a GPU timestamp around every
    /// step, for [`Program::profile`](super::Program::profile), where the
    /// adapter can ([`Gpu::timestamps`]). Off by default: a tracker frame
    /// (431 dispatches) would write 432 of them.
    pub profile: bool,
    /// How the kernel variant is chosen ([`Gpu::kernel_variant`]); by default by
    /// the adapter's device type.
    pub kernels: KernelChoice,
    /// The fused IMM's weight format ([`Gpu::imm_weights`]) as set: `None`
    /// chooses by the adapter's features; a name is parsed by [`Gpu::new`].
    pub imm_weights: Option<String>,
}

impl AdapterRequest {
    /// The request described by `TRAJTRACK_ADAPTER`, `WGPU_BACKEND`,
    /// `TRAJTRACK_PROFILE` ([`PROFILE_ENV`]) and `TRAJTRACK_KERNELS`
    /// ([`KERNELS_ENV`]; a value that names no variant is kept and
    /// reported by [`Gpu::new`]) and `TRAJTRACK_IMM_WEIGHTS`
    /// ([`IMM_WEIGHTS_ENV`], the same).
    pub fn from_env() -> Self {
        let kernels = std::env::var(KERNELS_ENV).ok();
        Self {
            name_contains: std::env::var(ADAPTER_ENV).ok().filter(|s| !s.is_empty()),
            backends: wgpu::Backends::from_env(),
            profile: std::env::var(PROFILE_ENV).is_ok_and(|v| !v.is_empty() && v != "0"),
            kernels: KernelChoice::from_setting(kernels.as_deref()),
            imm_weights: std::env::var(IMM_WEIGHTS_ENV).ok(),
        }
    }

    /// This request with timestamps on (`profile`) or off.
    pub fn with_profile(self, profile: bool) -> Self {
        Self { profile, ..self }
    }

    /// This request with the kernel variant chosen by `kernels`.
    pub fn with_kernels(self, kernels: KernelChoice) -> Self {
        Self { kernels, ..self }
    }

    /// This request with the fused IMM's weights stored as `format`.
    pub fn with_imm_weights(self, format: WeightFormat) -> Self {
        Self {
            imm_weights: Some(format.name().to_string()),
            ..self
        }
    }
}

/// A GPU device with its queue and what trajtrack needs to know about it.
pub struct Gpu {
    /// The wgpu device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The chosen adapter's description.
    pub info: wgpu::AdapterInfo,
    /// Why this adapter was chosen.
    pub reason: String,
    /// The instance flags it runs under ([`instance_descriptor`]).
    pub instance_flags: wgpu::InstanceFlags,
    /// Whether programs on this device write per-step timestamps: asked
    /// for ([`AdapterRequest::profile`]) and supported inside compute passes.
    pub timestamps: bool,
    /// The kernel variant the families that have variants record
    /// (`ops::variant`), chosen when the device was opened.
    pub kernel_variant: KernelVariant,
    /// How the fused IMM (the `tiled` variant's) stores its weight
    /// matrices, chosen when the device was opened.
    pub imm_weights: WeightFormat,
    /// Compiled pipelines by shader file, entry point and constants.
    pub(super) kernels: Mutex<HashMap<String, wgpu::ComputePipeline>>,
    /// The first wgpu error no error scope caught since it was last taken
    /// (wgpu's default would panic).
    uncaptured: Arc<Mutex<Option<String>>>,
}

/// Preference rank of a device type: hardware first, then the software adapter.
fn rank(kind: wgpu::DeviceType) -> u8 {
    match kind {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

impl Gpu {
    /// Opens the adapter chosen by the environment (see [`ADAPTER_ENV`]).
    pub fn from_env() -> Result<Self, GpuError> {
        Self::new(&AdapterRequest::from_env())
    }

    /// Opens the best adapter matching `request`: discrete, then integrated,
    /// then the software adapter (lavapipe/llvmpipe).
    pub fn new(request: &AdapterRequest) -> Result<Self, GpuError> {
        pollster::block_on(Self::new_async(request))
    }

    async fn new_async(request: &AdapterRequest) -> Result<Self, GpuError> {
        // GL only when asked for: probing EGL on a headless box just logs errors.
        let backends = request.backends.unwrap_or(wgpu::Backends::PRIMARY);
        let descriptor = instance_descriptor(backends);
        let instance_flags = descriptor.flags;
        let instance = wgpu::Instance::new(descriptor);
        let adapters = instance.enumerate_adapters(backends).await;
        let tried: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?}, {:?})", i.name, i.device_type, i.backend)
            })
            .collect();
        let wanted = request.name_contains.as_ref().map(|s| s.to_lowercase());
        let chosen = adapters
            .into_iter()
            .filter(|a| {
                let name = a.get_info().name.to_lowercase();
                wanted.as_ref().is_none_or(|w| name.contains(w.as_str()))
            })
            .min_by_key(|a| rank(a.get_info().device_type));
        let Some(adapter) = chosen else {
            let mut tried = if tried.is_empty() {
                format!("no adapters on backends {backends:?}")
            } else {
                tried.join(", ")
            };
            if let Some(w) = &request.name_contains {
                tried.push_str(&format!("; filter {ADAPTER_ENV}=`{w}` matched none"));
            }
            return Err(GpuError::NoAdapter { tried });
        };
        let info = adapter.get_info();
        let reason = match &request.name_contains {
            Some(w) => format!("name contains `{w}`"),
            None => format!("best device type available ({:?})", info.device_type),
        };
        let (kernel_variant, why_variant) =
            request
                .kernels
                .resolve(info.device_type)
                .map_err(|e| GpuError::Setting {
                    variable: KERNELS_ENV,
                    message: e.to_string(),
                })?;
        log::info!(
            "GPU adapter: {} ({:?}, {:?}, driver {} {}); chosen because {reason}; instance flags {instance_flags:?}; kernels {kernel_variant} ({why_variant})",
            info.name,
            info.device_type,
            info.backend,
            info.driver,
            info.driver_info
        );
        let available = adapter.features();
        let imm_weights = WeightFormat::from_setting(request.imm_weights.as_deref())
            .map_err(|message| GpuError::Setting {
                variable: IMM_WEIGHTS_ENV,
                message,
            })?
            .unwrap_or_else(|| WeightFormat::for_features(available));
        let stamp = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES;
        let timestamps = request.profile && available.contains(stamp);
        let required_features = if timestamps {
            stamp
        } else {
            wgpu::Features::empty()
        };
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("trajtrack"),
                required_features,
                required_limits: adapter.limits(),
                ..Default::default()
            })
            .await
            .map_err(|source| GpuError::RequestDevice {
                adapter: info.name.clone(),
                source,
            })?;
        let uncaptured = Arc::new(Mutex::new(None));
        let slot = Arc::clone(&uncaptured);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut first = slot.lock().unwrap_or_else(|p| p.into_inner());
            first.get_or_insert_with(|| e.to_string());
        }));
        Ok(Self {
            device,
            queue,
            info,
            reason,
            instance_flags,
            timestamps,
            kernel_variant,
            imm_weights,
            kernels: Mutex::default(),
            uncaptured,
        })
    }

    /// Fails with the first wgpu error that no error scope caught since the
    /// last call, and clears it. The device is shared, so the call that
    /// reports an error may be a later one than the call that caused it.
    pub fn take_device_error(&self) -> Result<(), GpuError> {
        let mut first = self.uncaptured.lock().unwrap_or_else(|p| p.into_inner());
        match first.take() {
            Some(message) => Err(GpuError::Device(message)),
            None => Ok(()),
        }
    }

    /// Whether wgpu runs its validation dispatch before every indirect
    /// dispatch on this device (see [`instance_descriptor`]): the instance
    /// flag; wgpu also needs compute shaders and indirect execution for
    /// it, which every adapter that runs trajtrack's programs has.
    pub fn validates_indirect(&self) -> bool {
        self.instance_flags
            .contains(wgpu::InstanceFlags::VALIDATION_INDIRECT_CALL)
    }

    /// Whether the adapter is a software one (`DeviceType::Cpu`, such as
    /// lavapipe).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// One line naming the adapter and the kernel variant, for reports
    /// next to every number: `name (type, backend, driver), kernels
    /// variant (families that have variants)`, and with the `tiled`
    /// kernels `, IMM weights format`.
    pub fn describe(&self) -> String {
        let weights = match self.kernel_variant {
            KernelVariant::Tiled => format!(", IMM weights {}", self.imm_weights),
            KernelVariant::Lavapipe => String::new(),
        };
        format!(
            "{} ({:?}, {:?}, {} {}), kernels {} ({}){weights}",
            self.info.name,
            self.info.device_type,
            self.info.backend,
            self.info.driver,
            self.info.driver_info,
            self.kernel_variant,
            FAMILIES.join(", ")
        )
    }
}
