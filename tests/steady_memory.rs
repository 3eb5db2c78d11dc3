//! Host memory stays flat while a tracker runs: a leak check, not a timing.
//!
//! With the tiny test weights (4-channel sparse convs) lavapipe once grew by
//! about 3.5 MB per frame, because it recompiled shaders whose loops were
//! bounded by uniform-buffer values at every dispatch (see
//! `ProgramBuilder::build`). This test keeps that from coming back on any
//! adapter. It is its own test binary so that no other test allocates in the
//! process while it samples the resident set.

mod common;
mod tracker_common;

use common::gpu;
use tracker_common::{car, frame, joined_weights};
use trajtrack::gpu::host_rss_bytes;
use trajtrack::tracker::Tracker;
use trajtrack::tracker::trajtrack::{TrajTrackConfig, TrajTrackModel};

/// Frames stepped before the first sample (pipelines compile at their first
/// dispatch, allocators warm up).
const WARMUP: usize = 5;
/// Frames between the two samples.
const FRAMES: usize = 40;
/// Most growth allowed over `FRAMES` frames: the old behaviour grew ~140 MB.
const TOLERANCE_BYTES: u64 = 16 << 20;

#[test]
fn host_memory_is_flat_over_tracker_steps() {
    let Some(_) = host_rss_bytes() else {
        eprintln!("no /proc/self/status here: nothing to sample");
        return;
    };
    let dir = std::env::temp_dir().join(format!("trajtrack-memory-{}", std::process::id()));
    let model = TrajTrackModel::load(joined_weights(&dir)).unwrap();
    let config = TrajTrackConfig {
        capacity: 2,
        ..TrajTrackConfig::default()
    };
    let mut tracker = Tracker::new(gpu(), &model, config).unwrap();
    // Two cars moving apart; the frames repeat so the work per step is steady.
    let boxes = |t: usize| {
        let s = (t % 8) as f64;
        [car(6.0 + 0.9 * s, 2.0), car(-4.0, -8.0 + 0.7 * s)]
    };
    let clouds: Vec<_> = (0..8).map(|t| frame(&boxes(t))).collect();
    let [a, b] = boxes(0);
    tracker.add_target(1, a, &clouds[0]).unwrap();
    tracker.add_target(2, b, &clouds[0]).unwrap();
    for t in 1..=WARMUP {
        tracker.step(&clouds[t % 8]).unwrap();
    }
    let before = host_rss_bytes().unwrap();
    for t in WARMUP + 1..=WARMUP + FRAMES {
        tracker.step(&clouds[t % 8]).unwrap();
    }
    let after = host_rss_bytes().unwrap();
    let grown = after.saturating_sub(before);
    eprintln!(
        "adapter {}: host RSS {before} B -> {after} B over {FRAMES} frames (+{grown} B, tolerance {TOLERANCE_BYTES} B)",
        gpu().describe()
    );
    assert!(
        grown <= TOLERANCE_BYTES,
        "host memory grew {grown} B over {FRAMES} frames"
    );
}
