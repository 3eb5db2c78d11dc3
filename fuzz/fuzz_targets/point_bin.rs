//! Fuzzes the KITTI (4 f32) and nuScenes (5 f32) point-file parsers.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use trajtrack::data::{KITTI_VALUES_PER_POINT, NUSCENES_VALUES_PER_POINT, parse_point_bin};

fuzz_target!(|data: &[u8]| {
    for stride in [KITTI_VALUES_PER_POINT, NUSCENES_VALUES_PER_POINT] {
        if let Ok(cloud) = parse_point_bin(data, stride, Path::new("fuzz.bin")) {
            assert_eq!(cloud.len() + cloud.dropped(), data.len() / (4 * stride));
            assert!(cloud.as_flat().iter().all(|v| v.is_finite()));
        }
    }
});
