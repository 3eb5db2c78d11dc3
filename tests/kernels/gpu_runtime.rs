//! Tests of the device context and of shader error reporting.

use crate::common;

use trajtrack::gpu::{AdapterRequest, Dispatch, Gpu, GpuError, ProgramBuilder, Shader};

#[test]
fn a_filter_matching_nothing_is_a_typed_error() {
    let request = AdapterRequest {
        name_contains: Some("no-such-adapter-xyz".into()),
        ..AdapterRequest::default()
    };
    match Gpu::new(&request) {
        Err(GpuError::NoAdapter { tried }) => {
            assert!(tried.contains("no-such-adapter-xyz"), "{tried}");
            let msg = GpuError::NoAdapter { tried }.to_string();
            assert!(msg.contains("mesa-vulkan-drivers"), "{msg}");
        }
        Err(e) => panic!("expected NoAdapter, got {e}"),
        Ok(g) => panic!("expected NoAdapter, got {}", g.describe()),
    }
}

#[test]
fn the_default_adapter_is_described() {
    let gpu = common::gpu();
    assert!(!gpu.describe().is_empty());
    assert!(!gpu.reason.is_empty());
}

#[test]
fn a_broken_shader_names_file_entry_and_error() {
    let bad = Shader {
        file: "broken.wgsl",
        source: "@compute @workgroup_size(1)\nfn main() { let x: u32 = 1.5; }\n",
        prelude: &[],
    };
    match common::gpu().kernel(&bad, "main", &[]) {
        Err(GpuError::Shader {
            file,
            entry,
            message,
        }) => {
            assert_eq!(file, "broken.wgsl");
            assert_eq!(entry, "main");
            assert!(
                message.contains("let x: u32 = 1.5"),
                "source missing from: {message}"
            );
        }
        other => panic!("expected a shader error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn a_missing_entry_point_is_a_typed_error() {
    let ok = Shader {
        file: "ok.wgsl",
        source: "@compute @workgroup_size(1)\nfn main() {}\n",
        prelude: &[],
    };
    assert!(matches!(
        common::gpu().kernel(&ok, "nope", &[]),
        Err(GpuError::Shader { .. })
    ));
    assert!(common::gpu().kernel(&ok, "main", &[]).is_ok());
}

#[test]
fn a_dispatch_over_the_adapter_limit_is_a_typed_error() {
    let gpu = common::gpu();
    let ok = Shader {
        file: "ok.wgsl",
        source: "@compute @workgroup_size(1)\nfn main() {}\n",
        prelude: &[],
    };
    let limit = gpu.device.limits().max_compute_workgroups_per_dimension;
    let mut b = ProgramBuilder::new(gpu);
    let k = gpu.kernel(&ok, "main", &[]).unwrap();
    b.step("too_wide", k, &[], &[], Dispatch::Direct([1, limit + 1, 1]));
    match b.build() {
        Err(GpuError::Dispatch {
            step,
            groups,
            limit: l,
        }) => {
            assert_eq!((step, groups, l), ("too_wide", [1, limit + 1, 1], limit));
        }
        other => panic!("expected a dispatch error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn an_error_wgpu_reports_is_a_typed_error_not_a_panic() {
    // A device of its own: the error slot is per device, and the shared one
    // serves the other tests of this binary at the same time.
    let gpu = Gpu::new(&AdapterRequest::from_env()).unwrap();
    let one_buffer = Shader {
        file: "one_buffer.wgsl",
        source: "@group(0) @binding(1) var<storage, read_write> y: array<f32>;\n\
                 @compute @workgroup_size(1)\nfn main() { y[0] = 1.0; }\n",
        prelude: &[],
    };
    let k = gpu.kernel(&one_buffer, "main", &[]).unwrap();
    let mut b = ProgramBuilder::new(&gpu);
    let (y, extra) = (b.tensor("y", 1), b.tensor("extra", 1));
    // Two tensors where the layout has one binding: wgpu rejects the bind group.
    b.step("mismatch", k, &[], &[y, extra], Dispatch::Direct([1, 1, 1]));
    match b.build() {
        Err(GpuError::Device(message)) => {
            assert!(message.contains("mismatch"), "{message}");
        }
        other => panic!("expected a device error, got {:?}", other.map(|_| ())),
    }
    // Taken once: the device goes on.
    assert!(gpu.take_device_error().is_ok());
}
