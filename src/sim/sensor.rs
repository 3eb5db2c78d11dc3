//! Spinning multi-beam LiDAR presets (nuScenes HDL-32E, KITTI HDL-64E).

use crate::options::option_values;
use glam::DVec3;

/// Which real sensor set-up a simulated scene imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensorPreset {
    /// nuScenes LIDAR_TOP: a 32-beam HDL-32E, key frames at 2 Hz.
    Nuscenes,
    /// KITTI: a 64-beam HDL-64E at 10 Hz.
    Kitti,
}

option_values!(SensorPreset, "sensor preset", {
    Nuscenes => "nuscenes",
    Kitti => "kitti",
});

/// The geometry and error model of a spinning LiDAR.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSpec {
    /// Beam elevations in radians, strictly ascending; beam i is ring i.
    pub beam_elevations: Vec<f64>,
    /// Number of azimuth steps in one full sweep.
    pub azimuth_steps: usize,
    /// Sensor origin in the ego frame (x forward, y left, z up; z above the ground).
    pub mount: DVec3,
    /// Yaw of the sensor frame relative to the ego frame, radians.
    pub mount_yaw: f64,
    /// Frame (key-frame) rate in Hz.
    pub frame_rate_hz: f64,
    /// Returns closer than this (metres) are discarded (they would hit the ego vehicle).
    pub min_range: f64,
    /// Returns farther than this (metres) are discarded.
    pub max_range: f64,
    /// Standard deviation of the Gaussian range noise, metres.
    pub range_noise_sigma: f64,
    /// Probability that a return is lost, before material and range effects.
    pub dropout: f64,
    /// Multiplier from reflectance in [0, 1] to the stored intensity.
    pub intensity_scale: f64,
    /// Rounding step of the stored intensity (1 for nuScenes' integers, 0.01 for KITTI).
    pub intensity_step: f64,
    /// Objects whose center is within this horizontal distance of the ego are annotated.
    pub annotation_range: f64,
}

impl SensorSpec {
    /// The sensor of a preset.
    pub fn preset(preset: SensorPreset) -> Self {
        match preset {
            SensorPreset::Nuscenes => Self::nuscenes(),
            SensorPreset::Kitti => Self::kitti(),
        }
    }

    /// HDL-32E as on nuScenes' LIDAR_TOP: 32 beams evenly from −30.67° to +10.67°,
    /// 1,000 azimuth steps, 1.84 m above the ground, sensor x pointing to the ego's right
    /// (as in the real calibration), key frames at 2 Hz.
    pub fn nuscenes() -> Self {
        let (lo, hi) = (-30.67_f64, 10.67_f64);
        let beam_elevations = (0..32)
            .map(|i| (lo + (hi - lo) * i as f64 / 31.0).to_radians())
            .collect();
        Self {
            beam_elevations,
            azimuth_steps: 1000,
            mount: DVec3::new(0.943, 0.0, 1.84),
            mount_yaw: -std::f64::consts::FRAC_PI_2,
            frame_rate_hz: 2.0,
            min_range: 1.5,
            max_range: 55.0,
            range_noise_sigma: 0.02,
            dropout: 0.03,
            intensity_scale: 255.0,
            intensity_step: 1.0,
            annotation_range: 50.0,
        }
    }

    /// HDL-64E as on KITTI: 64 beams (upper block +2° to −8.33° in 1/3° steps, lower block
    /// −8.83° to −24.33° in 1/2° steps), 2,000 azimuth steps, 1.73 m above the ground, 10 Hz.
    pub fn kitti() -> Self {
        let mut beam_elevations: Vec<f64> = (0..32)
            .map(|i| (2.0 - i as f64 / 3.0).to_radians())
            .chain((0..32).map(|i| (-8.83 - 0.5 * i as f64).to_radians()))
            .collect();
        beam_elevations.sort_by(f64::total_cmp);
        Self {
            beam_elevations,
            azimuth_steps: 2000,
            mount: DVec3::new(0.76, 0.0, 1.73),
            mount_yaw: 0.0,
            frame_rate_hz: 10.0,
            min_range: 2.5,
            max_range: 80.0,
            range_noise_sigma: 0.02,
            dropout: 0.02,
            intensity_scale: 1.0,
            intensity_step: 0.01,
            annotation_range: 60.0,
        }
    }

    /// Azimuth of step `step`, radians in [0, 2π).
    pub fn azimuth(&self, step: usize) -> f64 {
        std::f64::consts::TAU * step as f64 / self.azimuth_steps as f64
    }

    /// Time between two frames, seconds.
    pub fn frame_dt(&self) -> f64 {
        1.0 / self.frame_rate_hz
    }
}
