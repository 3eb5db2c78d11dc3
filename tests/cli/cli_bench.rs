//! `trajtrack bench` end to end at CI size: the JSON schema, that every
//! number is finite and positive, and that timestamps are opt-in (no timing
//! assertions).

use std::process::Command;

fn positive(v: &serde_json::Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite() && x > 0.0, "{what} = {x}");
    x
}

/// `trajtrack bench --config lite --batch 1 --frames 2 --warmup 1 --json`
/// plus `extra`; the report.
fn bench_lite(extra: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_trajtrack"))
        .args([
            "bench", "--config", "lite", "--batch", "1", "--frames", "2", "--warmup", "1", "--json",
        ])
        .args(extra)
        .env_remove("TRAJTRACK_PROFILE")
        .output()
        .expect("run trajtrack");
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON document")
}

/// The per-frame counts: dispatches, the indirect ones and wgpu's
/// validation dispatch before each where the device validates them.
fn check_dispatches(report: &serde_json::Value) -> &serde_json::Value {
    let d = &report["configs"][0]["dispatches"];
    let per_frame = positive(&d["per_frame"], "dispatches per frame");
    let indirect = positive(&d["indirect"], "indirect dispatches");
    assert!(indirect < per_frame);
    positive(&d["pipelines"], "pipelines");
    let validation = if report["indirect_validation"] == true {
        indirect
    } else {
        0.0
    };
    assert_eq!(d["wgpu_validation"].as_f64(), Some(validation), "{d}");
    d
}

#[test]
fn bench_lite_batch_1_prints_the_json_schema() {
    let report = bench_lite(&[]);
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
    // By default the crops are cut where the tracker cuts them: the host
    // with lavapipe's kernels, the GPU with the tiled ones.
    let tiled = report["adapter"]
        .as_str()
        .unwrap()
        .contains("kernels tiled");
    let (cut, frames) = if tiled { ("gpu", 2) } else { ("host", 0) };
    assert_eq!(c["cut"], cut);
    assert_eq!(c["frames_cut_on_gpu"], frames);
    let record = positive(&c["host_ms"]["record"], "record ms");
    let submit = positive(&c["host_ms"]["submit"], "submit ms");
    let mean = positive(&c["latency_ms"]["mean"], "mean");
    assert!(
        record + submit <= mean,
        "host record + submit are part of a frame"
    );
    // Timestamps are opt-in (--profile).
    assert_eq!(report["profile"], false);
    assert_eq!(report["timestamps"], false);
    assert_eq!(check_dispatches(&report)["timestamp_writes"], 0);
    assert!(c["gpu_ms"].is_null());
    assert!(c["passes_ms"].as_object().unwrap().is_empty());
}

#[test]
fn bench_profile_reports_gpu_time_per_pass_group() {
    let report = bench_lite(&["--profile"]);
    assert_eq!(report["profile"], true);
    let c = &report["configs"][0];
    let passes = c["passes_ms"].as_object().unwrap();
    let d = check_dispatches(&report);
    if report["timestamps"] == true {
        let per_frame = d["per_frame"].as_u64().unwrap();
        assert_eq!(d["timestamp_writes"].as_u64(), Some(per_frame + 1));
        let mut sum = 0.0;
        for group in [
            "voxelize",
            "sparse",
            "to_bev+conv_out",
            "fuser",
            "head",
            "imm",
        ] {
            sum += positive(&passes[group], group);
        }
        let total = positive(&c["gpu_ms"], "gpu_ms");
        assert!(
            total >= sum * (1.0 - 1e-9),
            "GPU total {total} < groups {sum}"
        );
    } else {
        // The adapter has no timestamps inside passes.
        assert_eq!(d["timestamp_writes"], 0);
        assert!(c["gpu_ms"].is_null() && passes.is_empty());
    }
}

/// `--cut gpu` and `--cut host` force the cut; the crops are the same.
#[test]
fn bench_cut_on_the_gpu_or_the_host_reports_it() {
    let gpu = bench_lite(&["--cut", "gpu"]);
    assert_eq!(gpu["configs"][0]["cut"], "gpu");
    assert_eq!(gpu["configs"][0]["frames_cut_on_gpu"], 2);
    let host = bench_lite(&["--cut", "host"]);
    let c = &host["configs"][0];
    assert_eq!(c["cut"], "host");
    assert_eq!(c["frames_cut_on_gpu"], 0);
    assert_eq!(c["mean_crop_points"], gpu["configs"][0]["mean_crop_points"]);
    let (g, h) = (check_dispatches(&gpu), check_dispatches(&host));
    assert_eq!(
        g["per_frame"].as_u64(),
        h["per_frame"].as_u64().map(|n| n + 3),
        "the sweep gather's 3"
    );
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
