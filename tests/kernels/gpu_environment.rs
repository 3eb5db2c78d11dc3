//! wgpu's `WGPU_*` instance settings reach the instance trajtrack opens
//! (`trajtrack::gpu::instance_descriptor`). The environment is process-wide,
//! so the settings are tried in child runs of this test binary.

use crate::common;

use std::process::Command;
use wgpu::{Backends, InstanceFlags};

/// Variable read by the child runs.
const INDIRECT: &str = "WGPU_VALIDATION_INDIRECT_CALL";
/// The test the child runs execute, by its name in this binary (the module
/// path without the crate).
fn child() -> String {
    let module = module_path!().split_once("::").map_or("", |(_, m)| m);
    format!("{module}::the_device_runs_under_the_environments_instance_flags")
}

#[test]
fn the_device_runs_under_the_environments_instance_flags() {
    let gpu = common::gpu();
    let wanted = std::env::var(INDIRECT).map_or_else(|_| dx12_usable(), |v| v != "0");
    let has = gpu
        .instance_flags
        .contains(InstanceFlags::VALIDATION_INDIRECT_CALL);
    assert_eq!(has, wanted, "{INDIRECT}: flags {:?}", gpu.instance_flags);
    println!("instance flags: {:?}", gpu.instance_flags);
}

/// Unset, trajtrack skips wgpu's indirect validation unless DX12 may be
/// chosen (`instance_descriptor`: there wgpu's check also fills
/// `num_workgroups`).
fn dx12_usable() -> bool {
    let backends = Backends::from_env().unwrap_or(Backends::PRIMARY);
    (backends & wgpu::Instance::enabled_backend_features()).contains(Backends::DX12)
}

#[test]
fn wgpu_validation_settings_are_taken_from_the_environment() {
    for value in [None, Some("0"), Some("1")] {
        let mut child_run = Command::new(std::env::current_exe().unwrap());
        child_run.args(["--exact", &child(), "--nocapture", "--test-threads", "1"]);
        match value {
            Some(v) => child_run.env(INDIRECT, v),
            None => child_run.env_remove(INDIRECT),
        };
        let out = child_run.output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && stdout.contains("1 passed"),
            "{INDIRECT}={value:?}:\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let listed = stdout.contains("VALIDATION_INDIRECT_CALL");
        let wanted = value.map_or_else(dx12_usable, |v| v == "1");
        assert_eq!(listed, wanted, "{INDIRECT}={value:?}:\n{stdout}");
    }
}

#[test]
fn the_descriptor_keeps_the_requested_backends() {
    let d = trajtrack::gpu::instance_descriptor(wgpu::Backends::VULKAN);
    assert_eq!(d.backends, wgpu::Backends::VULKAN);
    assert!(d.display.is_none());
    // Vulkan alone: every indirect argument is clamped, wgpu's check is skipped.
    if std::env::var_os(INDIRECT).is_none() {
        assert!(!d.flags.contains(InstanceFlags::VALIDATION_INDIRECT_CALL));
    }
}
