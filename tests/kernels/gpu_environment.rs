//! wgpu's `WGPU_*` instance settings reach the instance trajtrack opens
//! (`trajtrack::gpu::instance_descriptor`). The environment is process-wide,
//! so the settings are tried in child runs of this test binary.

use crate::common;

use std::process::Command;
use wgpu::InstanceFlags;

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
    // Unset: wgpu's default, which validates indirect dispatches in every build.
    let wanted = std::env::var(INDIRECT).map_or(true, |v| v != "0");
    let has = gpu
        .instance_flags
        .contains(InstanceFlags::VALIDATION_INDIRECT_CALL);
    assert_eq!(has, wanted, "{INDIRECT}: flags {:?}", gpu.instance_flags);
    println!("instance flags: {:?}", gpu.instance_flags);
}

#[test]
fn wgpu_validation_settings_are_taken_from_the_environment() {
    for value in ["0", "1"] {
        let out = Command::new(std::env::current_exe().unwrap())
            .args(["--exact", &child(), "--nocapture", "--test-threads", "1"])
            .env(INDIRECT, value)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && stdout.contains("1 passed"),
            "{INDIRECT}={value}:\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let listed = stdout.contains("VALIDATION_INDIRECT_CALL");
        assert_eq!(listed, value == "1", "{INDIRECT}={value}:\n{stdout}");
    }
}

#[test]
fn the_descriptor_keeps_the_requested_backends() {
    let d = trajtrack::gpu::instance_descriptor(wgpu::Backends::VULKAN);
    assert_eq!(d.backends, wgpu::Backends::VULKAN);
    assert!(d.display.is_none());
}
