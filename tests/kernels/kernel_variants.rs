//! Kernel variants (docs/gpu-runtime.md §5.3): how a device's variant is
//! chosen (by device type, forced by the request, `TRAJTRACK_KERNELS`
//! spelled), that a bad setting is a typed error, and that the device
//! reports its variant. The devices with a forced variant are
//! `common::variant_gpu`.

use crate::common::variant_gpu;
use trajtrack::gpu::{AdapterRequest, Gpu, GpuError, KERNELS_ENV};
use trajtrack::ops::variant::{FAMILIES, KernelChoice, KernelVariant, UnknownVariant};

#[test]
fn settings_spell_the_variants() {
    use KernelChoice::{ByDeviceType, Forced, Unknown};
    let cases = [
        (None, ByDeviceType),
        (Some(""), ByDeviceType),
        (Some("  "), ByDeviceType),
        (Some("lavapipe"), Forced(KernelVariant::Lavapipe)),
        (Some("tiled"), Forced(KernelVariant::Tiled)),
        (Some(" Tiled\n"), Forced(KernelVariant::Tiled)),
        (Some("LAVAPIPE"), Forced(KernelVariant::Lavapipe)),
        (
            Some("gpu"),
            Unknown(UnknownVariant {
                value: "gpu".to_string(),
            }),
        ),
    ];
    for (setting, want) in cases {
        assert_eq!(KernelChoice::from_setting(setting), want, "{setting:?}");
    }
    for v in KernelVariant::ALL {
        assert_eq!(v.name().parse::<KernelVariant>(), Ok(v));
        assert_eq!(v.to_string(), v.name());
    }
}

#[test]
fn device_types_choose_the_variant() {
    use wgpu::DeviceType::{Cpu, DiscreteGpu, IntegratedGpu, Other, VirtualGpu};
    for (t, want) in [
        (Cpu, KernelVariant::Lavapipe),
        (Other, KernelVariant::Lavapipe),
        (DiscreteGpu, KernelVariant::Tiled),
        (IntegratedGpu, KernelVariant::Tiled),
        (VirtualGpu, KernelVariant::Tiled),
    ] {
        assert_eq!(KernelVariant::for_device_type(t), want, "{t:?}");
        let (got, why) = KernelChoice::ByDeviceType.resolve(t).unwrap();
        assert_eq!(got, want, "{t:?}");
        assert!(why.contains(&format!("{t:?}")), "{why}");
        for v in KernelVariant::ALL {
            assert_eq!(KernelChoice::Forced(v).resolve(t).unwrap().0, v);
        }
    }
}

#[test]
fn an_unknown_variant_is_a_typed_error() {
    let request = AdapterRequest::from_env().with_kernels(KernelChoice::from_setting(Some("fast")));
    match Gpu::new(&request) {
        Err(e @ GpuError::Setting { variable, .. }) => {
            assert_eq!(variable, KERNELS_ENV);
            let text = e.to_string();
            for part in [KERNELS_ENV, "`fast`", "lavapipe", "tiled"] {
                assert!(text.contains(part), "{text} lacks {part}");
            }
        }
        Err(e) => panic!("expected GpuError::Setting, got {e}"),
        Ok(g) => panic!("expected GpuError::Setting, got {}", g.describe()),
    }
}

#[test]
fn the_device_runs_and_reports_its_variant() {
    let by_type =
        Gpu::new(&AdapterRequest::from_env().with_kernels(KernelChoice::ByDeviceType)).unwrap();
    let want = KernelVariant::for_device_type(by_type.info.device_type);
    assert_eq!(by_type.kernel_variant, want);
    for v in KernelVariant::ALL {
        let gpu = variant_gpu(v);
        assert_eq!(gpu.kernel_variant, v);
        let line = gpu.describe();
        assert!(line.contains(&format!("kernels {v}")), "{line}");
        assert!(FAMILIES.iter().all(|f| line.contains(f)), "{line}");
    }
}
