//! `trajtrack bench` end to end at CI size: the JSON schema and that every
//! number is finite and positive (no timing assertions).

use std::process::Command;

fn positive(v: &serde_json::Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite() && x > 0.0, "{what} = {x}");
    x
}

#[test]
fn bench_lite_batch_1_prints_the_json_schema() {
    let out = Command::new(env!("CARGO_BIN_EXE_trajtrack"))
        .args([
            "bench", "--config", "lite", "--batch", "1", "--frames", "2", "--warmup", "1", "--json",
        ])
        .output()
        .expect("run trajtrack");
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("stdout is one JSON document");
    assert!(!report["adapter"].as_str().unwrap().is_empty());
    let configs = report["configs"].as_array().unwrap();
    assert_eq!(configs.len(), 1);
    let c = &configs[0];
    assert_eq!(c["name"], "lite");
    assert_eq!(c["stage1"], "lite-car");
    assert_eq!(c["batch"], 1);
    assert_eq!(c["frames"], 2);
    let median = positive(&c["latency_ms"]["median"], "median");
    let p99 = positive(&c["latency_ms"]["p99"], "p99");
    assert!(p99 >= median);
    for key in [
        "fps",
        "target_fps",
        "gflops",
        "gflop_per_frame",
        "gpu_bytes",
        "rss_bytes",
    ] {
        positive(&c[key], key);
    }
    assert_eq!(c["fps"], c["target_fps"], "one target");
    // Crops cut around ground-truth cars of a simulated sweep hold points.
    positive(&c["mean_crop_points"], "mean_crop_points");
    let passes = c["passes_ms"].as_object().unwrap();
    if report["timestamps"] == true {
        for group in [
            "voxelize",
            "sparse",
            "to_bev+conv_out",
            "fuser",
            "head",
            "imm",
        ] {
            positive(&passes[group], group);
        }
    } else {
        assert!(passes.is_empty());
    }
}

#[test]
fn bench_rejects_a_zero_batch() {
    let out = Command::new(env!("CARGO_BIN_EXE_trajtrack"))
        .args(["bench", "--batch", "0"])
        .output()
        .expect("run trajtrack");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--batch"));
}

/// A start on a headless machine without `XDG_RUNTIME_DIR` prints no line
/// starting with `error:` (Mesa's complaint about the runtime directory)
/// when nothing failed.
#[test]
fn a_run_without_a_runtime_dir_prints_no_error_line() {
    let out = Command::new(env!("CARGO_BIN_EXE_trajtrack"))
        .args([
            "bench", "--config", "lite", "--batch", "1", "--frames", "1", "--warmup", "0", "--json",
        ])
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .expect("run trajtrack");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "failed: {stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error:")).collect();
    assert!(
        errors.is_empty(),
        "error lines on a successful run: {errors:?}"
    );
}
