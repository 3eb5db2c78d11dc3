//! Scene generation: world, traffic, motion, one LiDAR sweep per frame and annotations.

use super::agents::{self, AgentKind, Appearance};
use super::difficulty::Difficulty;
use super::ground::Ground;
use super::layout::{self, Street};
use super::motion::{self, AgentState, SIM_DT};
use super::raycast::{ScanNoise, ScanPoint, Scanner, SensorPose};
use super::sensor::{SensorPreset, SensorSpec};
use super::shapes::Prepared;
use super::traffic;
use crate::geometry::Box3;
use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// Sensor set-up.
    pub preset: SensorPreset,
    /// Difficulty preset.
    pub difficulty: Difficulty,
    /// Number of (key) frames per scene.
    pub frames: usize,
    /// Base seed; scene `i` of a run uses a stream derived from it.
    pub seed: u64,
}

/// A rigid motion made of a yaw about +z and a translation: p ↦ R(yaw)·p + translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawPose {
    /// Translation.
    pub translation: DVec3,
    /// Rotation about +z, radians.
    pub yaw: f64,
}

impl YawPose {
    /// Applies the motion to a point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        let (s, c) = self.yaw.sin_cos();
        DVec3::new(c * p.x - s * p.y, s * p.x + c * p.y, p.z) + self.translation
    }

    /// The inverse motion.
    pub fn inverse(&self) -> YawPose {
        let (s, c) = self.yaw.sin_cos();
        let t = self.translation;
        YawPose {
            translation: -DVec3::new(c * t.x + s * t.y, -s * t.x + c * t.y, t.z),
            yaw: -self.yaw,
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &YawPose) -> YawPose {
        YawPose {
            translation: self.apply(other.translation),
            yaw: self.yaw + other.yaw,
        }
    }

    /// Moves a box by this motion.
    pub fn apply_box(&self, b: &Box3) -> Box3 {
        Box3::new(self.apply(b.center), b.size, motion::wrap(b.yaw + self.yaw))
    }
}

/// One annotated object in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimObject {
    /// Instance id, unique within the scene, stable over frames.
    pub instance: u32,
    /// Category.
    pub kind: AgentKind,
    /// Box in the global frame.
    pub global_box: Box3,
    /// Number of this frame's LiDAR points inside the box.
    pub num_lidar_pts: u32,
}

/// One key frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SimFrame {
    /// Seconds since the scene start.
    pub time_s: f64,
    /// Ego pose: ego frame → global.
    pub ego_pose: YawPose,
    /// Points in the sensor frame.
    pub points: Vec<ScanPoint>,
    /// Annotated objects within the annotation range.
    pub objects: Vec<SimObject>,
}

/// A generated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SimScene {
    /// The sensor model used.
    pub sensor: SensorSpec,
    /// Sensor calibration: sensor frame → ego frame.
    pub sensor_to_ego: YawPose,
    /// Frames in time order.
    pub frames: Vec<SimFrame>,
}

impl SimScene {
    /// Sensor frame → global frame for frame `f`.
    pub fn sensor_to_global(&self, f: usize) -> YawPose {
        self.frames[f].ego_pose.compose(&self.sensor_to_ego)
    }
}

/// SplitMix64: derives independent 64-bit seeds from (seed, index).
pub fn derive_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        ^ index
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Counts the points inside `b` (inclusive bounds, all in one frame).
pub fn count_points_in_box(b: &Box3, points: &[ScanPoint]) -> u32 {
    let half = DVec3::new(0.5 * b.size.y, 0.5 * b.size.x, 0.5 * b.size.z);
    points
        .iter()
        .filter(|p| {
            let l = b.to_local(DVec3::new(
                p.xyz[0] as f64,
                p.xyz[1] as f64,
                p.xyz[2] as f64,
            ));
            l.x.abs() <= half.x && l.y.abs() <= half.y && l.z.abs() <= half.z
        })
        .count() as u32
}

/// Generates scene number `index` of the run described by `config`, entirely in memory.
pub fn generate_scene(config: &SimConfig, index: u64) -> SimScene {
    let sensor = SensorSpec::preset(config.preset);
    let params = config.difficulty.params();
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, index));
    let frame_dt = sensor.frame_dt();
    let duration = frame_dt * config.frames.saturating_sub(1) as f64;
    let street = Street {
        x_min: -sensor.max_range - 30.0,
        x_max: 11.0 * duration + sensor.max_range + 30.0,
        cross_x: rng.random_range(0.2..0.7) * 11.0 * duration + 25.0,
    };
    let ground = Ground::random(&mut rng, 0.02, 0.25);
    let statics: Vec<Prepared> = layout::scenery(&street, &ground, &params, &mut rng)
        .into_iter()
        .map(Prepared::new)
        .collect();
    let traffic = traffic::populate(&street, &params, duration, &mut rng);
    let steps_per_frame = (frame_dt / SIM_DT).round() as usize;
    let steps = steps_per_frame * config.frames.saturating_sub(1);
    let history = motion::simulate(&traffic.plans, &traffic.routes, steps, &mut rng);
    let kept = motion::reject_overlaps(&traffic.plans, &history);
    let mut tows = vec![false; traffic.plans.len()];
    for p in &traffic.plans {
        if let motion::Motion::Towed { tractor } = p.motion {
            tows[tractor] = true;
        }
    }
    let looks: Vec<Appearance> = tows
        .iter()
        .map(|&tows| Appearance {
            reflectance: agents::sample_paint(&mut rng),
            cargo: !tows,
        })
        .collect();
    let street_to_global = YawPose {
        translation: DVec3::new(
            rng.random_range(300.0..2000.0),
            rng.random_range(300.0..2000.0),
            0.0,
        ),
        yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    };
    let sensor_to_ego = YawPose {
        translation: sensor.mount,
        yaw: sensor.mount_yaw,
    };
    let noise = ScanNoise {
        dropout: 1.0 - (1.0 - sensor.dropout) * (1.0 - params.extra_dropout),
        range_sigma: sensor.range_noise_sigma,
    };
    let annotation_range = sensor.annotation_range * params.annotation_range_scale;
    let mut scanner = Scanner::new(sensor.clone());
    let mut frames = Vec::with_capacity(config.frames);
    for f in 0..config.frames {
        let step = f * steps_per_frame;
        let ego = history[0][step];
        let ego_street = YawPose {
            translation: on_ground(&ground, ego.pos),
            yaw: ego.yaw,
        };
        let sensor_street = ego_street.compose(&sensor_to_ego);
        let mut prims = statics.clone();
        let mut boxes = Vec::new();
        for (i, plan) in traffic.plans.iter().enumerate().skip(1) {
            if !kept[i] {
                continue;
            }
            let s: AgentState = history[i][step];
            if s.pos.distance(ego.pos) > sensor.max_range.max(annotation_range) + 20.0 {
                continue;
            }
            let center = on_ground(&ground, s.pos) + DVec3::Z * (0.5 * plan.size.z);
            let b = Box3::new(center, plan.size, s.yaw);
            prims.extend(
                agents::body(plan.kind, &b, looks[i], s.gait, i as u32)
                    .into_iter()
                    .map(Prepared::new),
            );
            if s.pos.distance(ego.pos) <= annotation_range {
                boxes.push((i, plan.kind, b));
            }
        }
        let mut frame_rng =
            ChaCha8Rng::seed_from_u64(derive_seed(derive_seed(config.seed, index), f as u64 + 1));
        let pose = SensorPose {
            origin: sensor_street.translation,
            yaw: sensor_street.yaw,
        };
        let points = scanner.scan(pose, &ground, &prims, noise, &mut frame_rng);
        let to_sensor = sensor_street.inverse();
        let objects = boxes
            .into_iter()
            .map(|(i, kind, b)| SimObject {
                instance: i as u32,
                kind,
                global_box: street_to_global.apply_box(&b),
                num_lidar_pts: count_points_in_box(&to_sensor.apply_box(&b), &points),
            })
            .collect();
        frames.push(SimFrame {
            time_s: f as f64 * frame_dt,
            ego_pose: street_to_global.compose(&ego_street),
            points,
            objects,
        });
    }
    SimScene {
        sensor,
        sensor_to_ego,
        frames,
    }
}

fn on_ground(ground: &Ground, p: DVec2) -> DVec3 {
    DVec3::new(p.x, p.y, ground.height(p))
}
