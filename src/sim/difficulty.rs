//! Difficulty presets: traffic and clutter density (occlusion), annotation distance and sparsity.

use crate::options::option_values;

/// How hard the generated tracking data is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Difficulty {
    /// Light traffic, objects annotated only close to the sensor, few lost returns.
    Easy,
    /// Tuned to resemble nuScenes: most tracklets start with fewer than 15 points.
    Standard,
    /// Dense traffic and clutter, far annotations, many lost returns.
    Hard,
}

option_values!(Difficulty, "difficulty", {
    Easy => "easy",
    Standard => "standard",
    Hard => "hard",
});

/// The knobs a difficulty sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DifficultyParams {
    /// Mean extra gap between moving vehicles in a lane, metres (smaller: denser traffic).
    pub traffic_gap: f64,
    /// Fraction of parking slots that hold a parked vehicle.
    pub parked_fill: f64,
    /// Pedestrians per 100 m of sidewalk, per side.
    pub pedestrians_per_100m: f64,
    /// Cyclists per 100 m of bike lane, per direction.
    pub cyclists_per_100m: f64,
    /// Probability that a tree stands at each tree slot.
    pub tree_fill: f64,
    /// Multiplier on the sensor's annotation range (distance to the sensor).
    pub annotation_range_scale: f64,
    /// Extra probability that a return is lost (sparsity).
    pub extra_dropout: f64,
}

impl Difficulty {
    /// The parameters of this preset.
    pub fn params(self) -> DifficultyParams {
        match self {
            Difficulty::Easy => DifficultyParams {
                traffic_gap: 70.0,
                parked_fill: 0.25,
                pedestrians_per_100m: 4.0,
                cyclists_per_100m: 0.3,
                tree_fill: 0.2,
                annotation_range_scale: 0.6,
                extra_dropout: 0.0,
            },
            Difficulty::Standard => DifficultyParams {
                traffic_gap: 35.0,
                parked_fill: 0.7,
                pedestrians_per_100m: 8.0,
                cyclists_per_100m: 0.5,
                tree_fill: 0.5,
                annotation_range_scale: 1.0,
                extra_dropout: 0.2,
            },
            Difficulty::Hard => DifficultyParams {
                traffic_gap: 18.0,
                parked_fill: 0.9,
                pedestrians_per_100m: 12.0,
                cyclists_per_100m: 0.8,
                tree_fill: 0.8,
                annotation_range_scale: 1.1,
                extra_dropout: 0.35,
            },
        }
    }
}
