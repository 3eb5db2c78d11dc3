//! Fuzzes the KITTI label parser and the camera → velodyne conversion.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use trajtrack::data::kitti::{IDEAL_TR_VELO_CAM, VeloToCam, parse_labels};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let path = Path::new("fuzz/label.txt");
    let Ok(rows) = parse_labels(text, path) else { return };
    let velo = VeloToCam::from_rows(&IDEAL_TR_VELO_CAM, path).expect("ideal calib is invertible");
    for row in &rows {
        if let Ok(b) = velo.label_to_velo(row, path) {
            assert!(b.center.is_finite() && b.size.min_element() >= 0.0);
        }
    }
});
