//! Fuzzes the KITTI calibration parser and the Tr_velo_cam inversion.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use trajtrack::data::kitti::{VeloToCam, parse_calib};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let calib = parse_calib(text);
    if let Ok(velo) = VeloToCam::from_calib(&calib, Path::new("fuzz/calib.txt")) {
        assert!(velo.inverse.is_finite() || !velo.forward.is_finite());
    }
});
