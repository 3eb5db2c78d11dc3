//! The LiDAR scenario simulator: a street world with moving agents, swept by a simulated
//! spinning LiDAR, annotated per frame like nuScenes (box, category, instance, point count).
//!
//! Everything happens in memory ([`generate_scene`]); writing datasets to disk goes through
//! the format writers of [`crate::data`]. The same seed gives the same scene on any machine:
//! all randomness comes from `ChaCha8Rng` streams derived from the seed, in a fixed order.
//!
//! Frames: the world is laid out in a *street frame* (main road along +x); the scene's global
//! frame is that frame rotated about +z and shifted by a random pose. Points are stored in the
//! sensor frame; `SimScene::sensor_to_global` maps them to the global frame.

mod agents;
mod bev;
mod difficulty;
mod export;
mod ground;
mod layout;
mod material;
mod motion;
mod raycast;
mod route;
mod scene;
mod sensor;
mod shapes;
mod traffic;

pub use agents::AgentKind;
pub use bev::frame_bev;
pub use difficulty::{Difficulty, DifficultyParams};
pub use export::{OutputFormat, category, scene_input};
pub use ground::Ground;
pub use material::Material;
pub use motion::{MAX_ACCEL, MAX_BRAKE, MAX_WALK_ACCEL, SIM_DT, wrap as wrap_angle};
pub use raycast::{ScanNoise, Scanner, SensorPose};
pub use scene::{SimConfig, SimFrame, SimObject, SimScene, derive_seed, generate_scene};
pub use sensor::{SensorPreset, SensorSpec};
pub use shapes::{Hit, Prepared, Primitive, STATIC_OWNER, Shape};
