//! Tracker tests, one test binary: the TrajTrack tracker through its
//! streaming API, the Kalman baseline and the shipped car weights on parked
//! cars. Each module was its own test crate (tests/README.md).

#[path = "../common/mod.rs"]
mod common;
#[path = "../tracker_common/mod.rs"]
mod tracker_common;

mod shipped_parked_bias;
mod tracker_kalman;
mod tracker_trajtrack;
