//! The LiDAR scenario simulator: a street world with moving agents, swept by a simulated
//! spinning LiDAR, annotated per frame like nuScenes (box, category, instance, point count).
//!
//! - **World**: a four-lane road (street-frame x axis) with bike and
//!   parking lanes, crossed by a side street; curbs, poles, trees (porous crowns), bushes,
//!   walls and buildings; a gently sloped ground with smooth bumps ([`Ground`]).
//! - **Agents**: cars, trucks (some towing trailers), buses, cyclists and pedestrians with
//!   nuScenes-like sizes and speeds, built from several solids (body, cabin, glass, wheels;
//!   legs, torso, arms, head). Vehicles follow routes with a kinematic bicycle model, pure
//!   pursuit steering (rate-limited), IDM car following, curve speed limits, lane changes
//!   and stop-and-go; trailers follow the hitch kinematics; pedestrians walk to goals with an
//!   Ornstein–Uhlenbeck heading random walk. An agent that would ever overlap an earlier one
//!   is dropped whole, so nothing overlaps and nothing teleports. Parked vehicles are agents
//!   too (annotated, as in nuScenes).
//! - **Sensor** ([`SensorSpec`]): nuScenes HDL-32E (32 beams, 1,000 azimuth steps, 2 Hz,
//!   sensor x to the ego's right) or KITTI HDL-64E (64 beams, 2,000 steps, 10 Hz); nearest
//!   hit wins ([`Scanner`]), with range noise, dropout, weak far returns, lossy glass and
//!   intensity = reflectance · cos(incidence).
//! - **Annotations**: every agent within the annotation range of the ego (50 m nuScenes,
//!   60 m KITTI, scaled by the [`Difficulty`]) in every frame, with `num_lidar_pts` counted
//!   by [`crate::geometry::count_points_in_box`]; the ego is not annotated.
//! - **Output**: [`scene_input`] turns a scene into the writers' input; split membership is
//!   encoded in nuScenes scene names and KITTI sequence numbers (see `trajtrack simulate`).
//!
//! Everything happens in memory ([`generate_scene`]). The same seed gives the same bytes on
//! any machine: all randomness comes from `ChaCha8Rng` streams derived from the seed (one for
//! the world and motion, one per frame for the sweep), nothing iterates a hash map, and frames
//! are swept on threads that share nothing mutable.
//!
//! Frames: the world is laid out in a *street frame*; the scene's global frame is that frame
//! rotated about +z and shifted by a random pose. Points are stored in the sensor frame;
//! [`SimScene::sensor_to_global`] maps them to the global frame.

mod agents;
mod difficulty;
mod export;
mod ground;
mod layout;
mod material;
mod motion;
mod point_grid;
mod raycast;
mod route;
mod scene;
mod sensor;
mod shapes;
mod tracklets;
mod traffic;
mod trajectories;

pub use agents::AgentKind;
pub use difficulty::{Difficulty, DifficultyParams};
pub use export::{OutputFormat, category, scene_input};
pub use ground::Ground;
pub use material::Material;
pub use motion::wrap as wrap_angle;
pub use raycast::{ScanNoise, Scanner, SensorPose};
pub use scene::{SimConfig, SimFrame, SimObject, SimScene, generate_scene, generate_scene_motion};
pub use sensor::{SensorPreset, SensorSpec};
pub use shapes::{Hit, Prepared, Primitive, STATIC_OWNER, Shape};
pub use tracklets::scene_tracklets;
pub use trajectories::{SimTrajectory, scene_trajectories};
