//! Scene generation: world, traffic, motion, one LiDAR sweep per frame and annotations.

use super::agents::{self, AgentKind, Appearance};
use super::difficulty::Difficulty;
use super::ground::Ground;
use super::layout::{self, Street};
use super::motion::{self, AgentState, SIM_DT};
use super::point_grid::PointGrid;
use super::raycast::{ScanNoise, Scanner, SensorPose};
use super::sensor::{SensorPreset, SensorSpec};
use super::shapes::Prepared;
use super::traffic;
use crate::geometry::{Box3, PointCloud, Pose};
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
    pub ego_pose: Pose,
    /// Points in the sensor frame.
    pub points: PointCloud,
    /// Annotated objects within the annotation range.
    pub objects: Vec<SimObject>,
}

/// A generated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SimScene {
    /// The sensor model used.
    pub sensor: SensorSpec,
    /// Sensor calibration: sensor frame → ego frame.
    pub sensor_to_ego: Pose,
    /// Frames in time order.
    pub frames: Vec<SimFrame>,
}

impl SimScene {
    /// Sensor frame → global frame for frame `f`.
    pub fn sensor_to_global(&self, f: usize) -> Pose {
        self.frames[f].ego_pose.compose(&self.sensor_to_ego)
    }
}

/// SplitMix64: derives independent 64-bit seeds from (seed, index).
fn derive_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        ^ index
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Generates scene number `index` of the run described by `config`, entirely in memory.
pub fn generate_scene(config: &SimConfig, index: u64) -> SimScene {
    generate(config, index, true)
}

/// The same scene as [`generate_scene`] (same world, motion and annotations)
/// without the LiDAR sweep: every frame's cloud is empty and every
/// `num_lidar_pts` is 0. Trajectories of thousands of scenes cost seconds.
pub fn generate_scene_motion(config: &SimConfig, index: u64) -> SimScene {
    generate(config, index, false)
}

fn generate(config: &SimConfig, index: u64, scan: bool) -> SimScene {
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
    let street_to_global = Pose::from_yaw(
        DVec3::new(
            rng.random_range(300.0..2000.0),
            rng.random_range(300.0..2000.0),
            0.0,
        ),
        rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    );
    let sensor_to_ego = Pose::from_yaw(sensor.mount, sensor.mount_yaw);
    let noise = ScanNoise {
        dropout: 1.0 - (1.0 - sensor.dropout) * (1.0 - params.extra_dropout),
        range_sigma: sensor.range_noise_sigma,
    };
    let annotation_range = sensor.annotation_range * params.annotation_range_scale;
    let maker = FrameMaker {
        sensor: &sensor,
        ground: &ground,
        statics: &statics,
        plans: &traffic.plans,
        history: &history,
        kept: &kept,
        looks: &looks,
        street_to_global,
        sensor_to_ego,
        noise,
        annotation_range,
        steps_per_frame,
        frame_seed: derive_seed(config.seed, index),
        scan,
    };
    let frames = maker.all_frames(config.frames);
    SimScene {
        sensor,
        sensor_to_ego,
        frames,
    }
}

/// Everything a frame needs, shared read-only by the worker threads.
struct FrameMaker<'a> {
    sensor: &'a SensorSpec,
    ground: &'a Ground,
    statics: &'a [Prepared],
    plans: &'a [motion::AgentPlan],
    history: &'a [Vec<AgentState>],
    kept: &'a [bool],
    looks: &'a [Appearance],
    street_to_global: Pose,
    sensor_to_ego: Pose,
    noise: ScanNoise,
    annotation_range: f64,
    steps_per_frame: usize,
    frame_seed: u64,
    /// Whether frames are swept (else clouds are empty).
    scan: bool,
}

impl FrameMaker<'_> {
    /// Frames `0..n`, swept on up to 8 threads. Each frame has its own random stream, so
    /// the result does not depend on the number of threads.
    fn all_frames(&self, n: usize) -> Vec<SimFrame> {
        let threads = std::thread::available_parallelism()
            .map_or(1, |t| t.get())
            .clamp(1, 8)
            .min(n.max(1));
        let mut slots: Vec<Option<SimFrame>> = vec![None; n];
        std::thread::scope(|scope| {
            let workers: Vec<_> = (0..threads)
                .map(|t| {
                    scope.spawn(move || {
                        let mut scanner = Scanner::new(self.sensor.clone());
                        (t..n)
                            .step_by(threads)
                            .map(|f| (f, self.frame(f, &mut scanner)))
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            for w in workers {
                // A worker only panics if the simulator has a bug; pass the panic on.
                for (f, frame) in w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)) {
                    slots[f] = Some(frame);
                }
            }
        });
        slots.into_iter().flatten().collect()
    }

    /// Frame `f`: place the agents, sweep, annotate.
    fn frame(&self, f: usize, scanner: &mut Scanner) -> SimFrame {
        let step = f * self.steps_per_frame;
        let ego = self.history[0][step];
        let ego_street = Pose::from_yaw(on_ground(self.ground, ego.pos), ego.yaw);
        let sensor_street = ego_street.compose(&self.sensor_to_ego);
        let sensor_yaw = ego.yaw + self.sensor.mount_yaw;
        let mut prims = if self.scan {
            self.statics.to_vec()
        } else {
            Vec::new()
        };
        let mut boxes = Vec::new();
        let reach = self.sensor.max_range.max(self.annotation_range) + 20.0;
        for (i, plan) in self.plans.iter().enumerate().skip(1) {
            let s: AgentState = self.history[i][step];
            if !self.kept[i] || s.pos.distance(ego.pos) > reach {
                continue;
            }
            let center = on_ground(self.ground, s.pos) + DVec3::Z * (0.5 * plan.size.z);
            let b = Box3::new(center, plan.size, s.yaw);
            if self.scan {
                let parts = agents::body(plan.kind, &b, self.looks[i], s.gait, i as u32);
                prims.extend(parts.into_iter().map(Prepared::new));
            }
            if s.pos.distance(ego.pos) <= self.annotation_range {
                boxes.push((i, plan.kind, b));
            }
        }
        let points = if self.scan {
            let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(self.frame_seed, f as u64 + 1));
            let pose = SensorPose {
                origin: sensor_street.translation,
                yaw: sensor_yaw,
            };
            scanner.scan(pose, self.ground, &prims, self.noise, &mut rng)
        } else {
            PointCloud::from_points(Vec::new())
        };
        let to_sensor = sensor_street.inverse();
        let grid = PointGrid::new(&points, self.sensor.max_range + 1.0, 2.0);
        let objects = boxes
            .into_iter()
            .map(|(i, kind, b)| SimObject {
                instance: i as u32,
                kind,
                global_box: upright(&self.street_to_global, &b),
                num_lidar_pts: grid.count_in_box(&points, &upright(&to_sensor, &b)) as u32,
            })
            .collect();
        SimFrame {
            time_s: f as f64 * self.sensor.frame_dt(),
            ego_pose: self.street_to_global.compose(&ego_street),
            points,
            objects,
        }
    }
}

/// Moves an upright box by a yaw-only pose (which always keeps it upright).
fn upright(pose: &Pose, b: &Box3) -> Box3 {
    pose.apply_box(b)
        .unwrap_or_else(|e| unreachable!("yaw-only pose tilted a box: {e}"))
}

fn on_ground(ground: &Ground, p: DVec2) -> DVec3 {
    DVec3::new(p.x, p.y, ground.height(p))
}
