//! Kernel variants (docs/gpu-runtime.md §5.3): how a device's variant is
//! chosen (by device type, forced by the request, `TRAJTRACK_KERNELS`
//! spelled), that a bad setting is a typed error, and that the device
//! reports its variant. The devices with a forced variant are
//! `common::variant_gpu`.

use crate::common::{half_gpu, variant_gpu};
use half::f16;
use trajtrack::gpu::{AdapterRequest, Gpu, GpuError, IMM_WEIGHTS_ENV, KERNELS_ENV};
use trajtrack::ops::rowwise::Arena;
use trajtrack::ops::variant::{
    FAMILIES, KernelChoice, KernelVariant, UnknownVariant, WeightFormat,
};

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

#[test]
fn imm_weight_formats_are_spelled_chosen_and_reported() {
    assert_eq!(WeightFormat::from_setting(None), Ok(None));
    assert_eq!(WeightFormat::from_setting(Some(" ")), Ok(None));
    assert_eq!(
        WeightFormat::from_setting(Some("F16\n")),
        Ok(Some(WeightFormat::F16))
    );
    assert_eq!(
        WeightFormat::from_setting(Some("f32")),
        Ok(Some(WeightFormat::F32))
    );
    let bad = WeightFormat::from_setting(Some("bf16")).unwrap_err();
    assert!(bad.contains("`bf16`") && bad.contains("f16"), "{bad}");
    assert_eq!(
        WeightFormat::for_features(wgpu::Features::SHADER_F16),
        WeightFormat::F16
    );
    assert_eq!(
        WeightFormat::for_features(wgpu::Features::empty()),
        WeightFormat::F32
    );
    let mut request = AdapterRequest::from_env();
    request.imm_weights = Some("bf16".to_string());
    match Gpu::new(&request) {
        Err(e @ GpuError::Setting { variable, .. }) => {
            assert_eq!(variable, IMM_WEIGHTS_ENV);
            assert!(e.to_string().contains("`bf16`"), "{e}");
        }
        Err(e) => panic!("expected GpuError::Setting, got {e}"),
        Ok(g) => panic!("expected GpuError::Setting, got {}", g.describe()),
    }
    let half = half_gpu();
    assert_eq!(half.imm_weights, WeightFormat::F16);
    assert!(
        half.describe().ends_with(", IMM weights f16"),
        "{}",
        half.describe()
    );
    let lavapipe = variant_gpu(KernelVariant::Lavapipe).describe();
    assert!(!lavapipe.contains("IMM weights"), "{lavapipe}");
}

/// The f16 arena pairs neighbouring inputs of one output in a word (low
/// half first), the last pair of an odd input width half empty; biases stay f32.
#[test]
fn an_f16_arena_pairs_inputs_of_one_output() {
    // W [out 2, inp 3] in PyTorch's layout, b [2].
    let w = [1.0f32, 2.0, 3.0, -4.0, 0.5, 0.25];
    let b = [7.0f32, -8.0];
    let mut a = Arena::new(WeightFormat::F16);
    let r = a.linear((3, 2), &w, &b, true) as usize;
    let l = a.records[r];
    let half =
        |word: u32, hi: bool| f16::from_bits((word >> if hi { 16 } else { 0 }) as u16).to_f32();
    let at = |k: usize, o: usize| half(a.words[l.wo as usize + (k / 2) * 2 + o], k % 2 == 1);
    for o in 0..2 {
        for k in 0..3 {
            assert_eq!(at(k, o), w[o * 3 + k], "W[{k}][{o}]");
        }
        assert_eq!(at(3, o), 0.0, "padding of output {o}");
        assert_eq!(f32::from_bits(a.words[l.bo as usize + o]), b[o]);
    }
    assert_eq!(a.words.len(), 2 * 2 + 2);
    let mut f = Arena::new(WeightFormat::F32);
    f.linear((3, 2), &w, &b, true);
    assert_eq!(f.words.len(), 3 * 2 + 2);
}
