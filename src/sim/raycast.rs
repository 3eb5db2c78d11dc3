//! The ray caster: one full sweep of a spinning LiDAR, nearest hit wins.
//!
//! Primitives are binned by the azimuth interval they cover as seen from the sensor and by
//! the beams whose elevations can reach them, so each ray tests only a handful of solids.

use super::ground::Ground;
use super::material::Material;
use super::sensor::SensorSpec;
use super::shapes::{Hit, Prepared};
use crate::geometry::PointCloud;
use glam::DVec3;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Noise applied on top of the geometric returns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanNoise {
    /// Probability that any return is lost.
    pub dropout: f64,
    /// Standard deviation of the range noise, metres.
    pub range_sigma: f64,
}

impl ScanNoise {
    /// No dropout and no range noise: exact geometry (for tests).
    pub const EXACT: ScanNoise = ScanNoise {
        dropout: 0.0,
        range_sigma: 0.0,
    };
}

/// The pose of the sensor in the world for one sweep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorPose {
    /// Sensor origin.
    pub origin: DVec3,
    /// Yaw of the sensor x axis, radians.
    pub yaw: f64,
}

#[derive(Clone, Copy, Debug)]
struct BinEntry {
    primitive: u32,
    beam_lo: u16,
    beam_hi: u16,
}

/// Reusable ray caster for one sensor.
pub struct Scanner {
    sensor: SensorSpec,
    bins: Vec<Vec<BinEntry>>,
    beam_trig: Vec<(f64, f64)>,
    azimuth_trig: Vec<(f64, f64)>,
}

/// Maximum number of porous surfaces a ray may pass through.
const MAX_PASS_THROUGH: usize = 4;

impl Scanner {
    /// A scanner for `sensor`.
    pub fn new(sensor: SensorSpec) -> Self {
        let beam_trig = sensor.beam_elevations.iter().map(|e| e.sin_cos()).collect();
        let azimuth_trig = (0..sensor.azimuth_steps)
            .map(|s| sensor.azimuth(s).sin_cos())
            .collect();
        let bins = vec![Vec::new(); sensor.azimuth_steps];
        Self {
            sensor,
            bins,
            beam_trig,
            azimuth_trig,
        }
    }

    /// The sensor this scanner models.
    pub fn sensor(&self) -> &SensorSpec {
        &self.sensor
    }

    /// Casts one full sweep from `pose` against `ground` and `primitives`; the returns are
    /// (x, y, z, intensity) in the sensor frame, in azimuth-major, beam-minor order.
    pub fn scan(
        &mut self,
        pose: SensorPose,
        ground: &Ground,
        primitives: &[Prepared],
        noise: ScanNoise,
        rng: &mut impl Rng,
    ) -> PointCloud {
        self.bin(pose, primitives);
        let (sy, cy) = pose.yaw.sin_cos();
        let n_beams = self.beam_trig.len();
        let mut points = Vec::with_capacity(self.sensor.azimuth_steps * n_beams * 3 / 4);
        for step in 0..self.sensor.azimuth_steps {
            let (sa, ca) = self.azimuth_trig[step];
            for beam in 0..n_beams {
                let (se, ce) = self.beam_trig[beam];
                let local = DVec3::new(ce * ca, ce * sa, se);
                let dir = DVec3::new(
                    cy * local.x - sy * local.y,
                    sy * local.x + cy * local.y,
                    local.z,
                );
                let bin = &self.bins[step];
                if let Some(p) = self.cast(
                    pose.origin,
                    dir,
                    local,
                    beam,
                    bin,
                    ground,
                    primitives,
                    noise,
                    rng,
                ) {
                    points.push(p);
                }
            }
        }
        PointCloud::from_points(points)
    }

    /// Fills the azimuth bins for this pose.
    fn bin(&mut self, pose: SensorPose, primitives: &[Prepared]) {
        for bin in &mut self.bins {
            bin.clear();
        }
        let n = self.sensor.azimuth_steps as i64;
        let step = std::f64::consts::TAU / n as f64;
        let elev = &self.sensor.beam_elevations;
        for (index, p) in primitives.iter().enumerate() {
            let dx = p.center_xy.0 - pose.origin.x;
            let dy = p.center_xy.1 - pose.origin.y;
            let dist = dx.hypot(dy);
            let r = p.radius_xy;
            if dist - r > self.sensor.max_range {
                continue;
            }
            let (first, last, elev_lo, elev_hi) = if dist <= r + 1e-9 {
                (0, n - 1, f64::NEG_INFINITY, f64::INFINITY)
            } else {
                let half = (r / dist).asin();
                let center = dy.atan2(dx) - pose.yaw;
                let first = ((center - half) / step).floor() as i64;
                let last = ((center + half) / step).ceil() as i64;
                let (near, far) = (dist - r, dist + r);
                let (dz0, dz1) = (p.z_min - pose.origin.z, p.z_max - pose.origin.z);
                let lo = dz0.atan2(near).min(dz0.atan2(far));
                let hi = dz1.atan2(near).max(dz1.atan2(far));
                (first, last.min(first + n - 1), lo, hi)
            };
            let beam_lo = elev.partition_point(|&e| e < elev_lo);
            let beam_hi = elev.partition_point(|&e| e <= elev_hi);
            if beam_lo >= beam_hi {
                continue;
            }
            let entry = BinEntry {
                primitive: index as u32,
                beam_lo: beam_lo as u16,
                beam_hi: beam_hi as u16,
            };
            for s in first..=last {
                self.bins[s.rem_euclid(n) as usize].push(entry);
            }
        }
    }

    /// Casts one ray; `local` is its direction in the sensor frame.
    #[allow(clippy::too_many_arguments)]
    fn cast(
        &self,
        origin: DVec3,
        dir: DVec3,
        local: DVec3,
        beam: usize,
        bin: &[BinEntry],
        ground: &Ground,
        primitives: &[Prepared],
        noise: ScanNoise,
        rng: &mut impl Rng,
    ) -> Option<[f32; 4]> {
        let max_range = self.sensor.max_range;
        let mut t_min = 0.0;
        for _ in 0..MAX_PASS_THROUGH {
            let mut best: Option<(Hit, usize)> = None;
            for e in bin {
                if beam < e.beam_lo as usize || beam >= e.beam_hi as usize {
                    continue;
                }
                let t_max = best.map_or(max_range, |(h, _)| h.t);
                if let Some(h) =
                    primitives[e.primitive as usize].intersect(origin, dir, t_min, t_max)
                {
                    best = Some((h, e.primitive as usize));
                }
            }
            let t_solid = best.map_or(max_range, |(h, _)| h.t);
            let (hit, material) = match ground.intersect(origin, dir, t_solid) {
                Some(t) if t > t_min => {
                    let p = origin + dir * t;
                    let normal = ground.normal(glam::DVec2::new(p.x, p.y));
                    (Hit { t, normal }, Material::Asphalt)
                }
                _ => {
                    let (h, i) = best?;
                    (h, primitives[i].primitive.material)
                }
            };
            let transmittance = material.transmittance();
            if transmittance > 0.0 && rng.random::<f64>() < transmittance {
                t_min = hit.t + 0.05;
                continue;
            }
            return self.to_return(hit, material, dir, local, noise, rng);
        }
        None
    }

    /// Turns a geometric hit into a noisy return, or loses it; `dir` is the world ray
    /// direction and `local` the same direction in the sensor frame.
    #[allow(clippy::too_many_arguments)]
    fn to_return(
        &self,
        hit: Hit,
        material: Material,
        dir: DVec3,
        local: DVec3,
        noise: ScanNoise,
        rng: &mut impl Rng,
    ) -> Option<[f32; 4]> {
        let s = &self.sensor;
        let gauss: f64 = StandardNormal.sample(rng);
        let range = hit.t + noise.range_sigma * gauss;
        if range < s.min_range || range > s.max_range {
            return None;
        }
        let cos_incidence = 0.0_f64.max(-hit.normal.dot(dir));
        let reflect = material.reflectance() * cos_incidence;
        let weak = (range / s.max_range).powi(2) * (1.0 - reflect.min(1.0)) * 0.5;
        let keep = (1.0 - noise.dropout) * (1.0 - material.extra_dropout()) * (1.0 - weak);
        if rng.random::<f64>() >= keep {
            return None;
        }
        let gauss: f64 = StandardNormal.sample(rng);
        let jitter = 1.0 + 0.05 * gauss;
        let value = (reflect * jitter).clamp(0.0, 1.0) * s.intensity_scale;
        let intensity = (value / s.intensity_step).round() * s.intensity_step;
        let xyz = local * range;
        Some([xyz.x as f32, xyz.y as f32, xyz.z as f32, intensity as f32])
    }
}
