//! Kernel variants: a kernel family may offer more than one implementation
//! of the same op, each tuned for a kind of adapter, with the same result up
//! to float rounding (docs/gpu-runtime.md §5.3).
//!
//! A device runs one [`KernelVariant`], chosen when it is opened
//! ([`Gpu::kernel_variant`](crate::gpu::Gpu::kernel_variant)) from the adapter's device
//! type ([`KernelVariant::for_device_type`]) unless the request forces one
//! ([`KernelChoice`], `TRAJTRACK_KERNELS`). A family with variants reads
//! the device's variant when it records a step
//! ([`ProgramBuilder::gpu`](crate::gpu::ProgramBuilder::gpu)) and appends
//! that variant's kernel; a family with one implementation ignores it.
//! Families with variants: [`FAMILIES`].

use std::fmt;
use std::str::FromStr;

/// The families that offer more than one variant (the others run the same
/// kernels under every variant).
pub const FAMILIES: &[&str] = &["sparse_conv", "conv2d", "imm"];

/// One implementation of the kernel families that have variants.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KernelVariant {
    /// Tuned for Mesa's software adapter (lavapipe): few lanes, each
    /// keeping many sums in registers, loads per multiply-add kept low.
    Lavapipe,
    /// Tuned for hardware adapters: workgroups of many lanes sharing
    /// tiles staged in workgroup memory.
    Tiled,
}

impl KernelVariant {
    /// Every variant, in the order their names are listed.
    pub const ALL: [KernelVariant; 2] = [Self::Lavapipe, Self::Tiled];

    /// The variant's name, as `TRAJTRACK_KERNELS` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Lavapipe => "lavapipe",
            Self::Tiled => "tiled",
        }
    }

    /// The variant for an adapter of device type `t`: [`Tiled`](Self::Tiled)
    /// on discrete, integrated and virtual GPUs, [`Lavapipe`](Self::Lavapipe)
    /// on the CPU (software) adapter and on adapters of unknown type.
    pub fn for_device_type(t: wgpu::DeviceType) -> Self {
        match t {
            wgpu::DeviceType::DiscreteGpu
            | wgpu::DeviceType::IntegratedGpu
            | wgpu::DeviceType::VirtualGpu => Self::Tiled,
            wgpu::DeviceType::Cpu | wgpu::DeviceType::Other => Self::Lavapipe,
        }
    }
}

impl fmt::Display for KernelVariant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How the fused IMM (`ops::rowwise::IMM`, the `tiled` variant) stores its
/// weight matrices. Arithmetic is f32 in both; biases, norms and tables
/// stay f32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum WeightFormat {
    /// f32 words.
    #[default]
    F32,
    /// IEEE half, two per word (neighbouring inputs of one output), read
    /// with WGSL's core `unpack2x16float`: half the bytes per weight, on
    /// every adapter (no `SHADER_F16` needed to read them).
    F16,
}

impl WeightFormat {
    /// Every format, in the order their names are listed.
    pub const ALL: [WeightFormat; 2] = [Self::F32, Self::F16];

    /// The format's name, as `TRAJTRACK_IMM_WEIGHTS` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Self::F32 => "f32",
            Self::F16 => "f16",
        }
    }

    /// The default for an adapter with `features`: [`F16`](Self::F16)
    /// where it has `SHADER_F16` (hardware with native half precision),
    /// [`F32`](Self::F32) elsewhere.
    pub fn for_features(features: wgpu::Features) -> Self {
        if features.contains(wgpu::Features::SHADER_F16) {
            Self::F16
        } else {
            Self::F32
        }
    }

    /// The format a setting spells (ignoring case and surrounding blanks):
    /// `None` when unset or blank, an error naming the value otherwise.
    pub fn from_setting(value: Option<&str>) -> Result<Option<Self>, String> {
        let Some(v) = value.filter(|v| !v.trim().is_empty()) else {
            return Ok(None);
        };
        let wanted = v.trim().to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|f| f.name() == wanted)
            .map(Some)
            .ok_or_else(|| format!("`{v}` names no weight format (expected one of: f32, f16)"))
    }
}

impl fmt::Display for WeightFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no [`KernelVariant`]'s.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{value}` names no kernel variant (expected one of: lavapipe, tiled)")]
pub struct UnknownVariant {
    /// The name as given.
    pub value: String,
}

impl FromStr for KernelVariant {
    type Err = UnknownVariant;

    /// Parses a variant's [`name`](Self::name), ignoring case and
    /// surrounding blanks.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let wanted = s.trim().to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|v| v.name() == wanted)
            .ok_or_else(|| UnknownVariant {
                value: s.to_string(),
            })
    }
}

/// How a device's kernel variant is chosen
/// ([`AdapterRequest::kernels`](crate::gpu::AdapterRequest::kernels)).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum KernelChoice {
    /// By the adapter's device type ([`KernelVariant::for_device_type`]).
    #[default]
    ByDeviceType,
    /// This variant, whatever the adapter.
    Forced(KernelVariant),
    /// A setting that names no variant; opening the device fails with it
    /// (`GpuError::Setting`).
    Unknown(UnknownVariant),
}

impl KernelChoice {
    /// The choice a setting spells: unset or blank is
    /// [`ByDeviceType`](Self::ByDeviceType), a variant's name forces it,
    /// anything else is [`Unknown`](Self::Unknown).
    pub fn from_setting(value: Option<&str>) -> Self {
        match value.filter(|v| !v.trim().is_empty()) {
            None => Self::ByDeviceType,
            Some(v) => v.parse().map_or_else(Self::Unknown, Self::Forced),
        }
    }

    /// The variant for an adapter of device type `t`, and why.
    pub fn resolve(&self, t: wgpu::DeviceType) -> Result<(KernelVariant, String), UnknownVariant> {
        match self {
            Self::ByDeviceType => Ok((
                KernelVariant::for_device_type(t),
                format!("by device type ({t:?})"),
            )),
            Self::Forced(v) => Ok((*v, "forced".to_string())),
            Self::Unknown(e) => Err(e.clone()),
        }
    }
}
