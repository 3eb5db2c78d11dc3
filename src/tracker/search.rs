//! Where Stage 1 looks for a target in the current frame: the box its
//! current crop is cut around (the search box). The paper crops both
//! frames around the last output; a motion prior moves the current crop
//! ahead, so a target that steps farther than the crop's half-width
//! between frames stays inside it (`docs/deviations.md` §6).

use crate::geometry::Box3;
use crate::options::ParseOptionError;
use std::fmt;
use std::str::FromStr;

/// How a target's search box follows from its outputs so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchCentre {
    /// The last output itself, as in the paper: both frames are cropped
    /// around the same box.
    #[default]
    Last,
    /// The last output moved by `gain` times its own last step in the
    /// ground plane (the last output's centre minus the one before it;
    /// none before the second output). `gain` 1 is constant velocity from
    /// the tracker's own boxes. Below 1 the prior is damped: a target that
    /// slows or stops, or a step that was Stage 1's error, moves the crop
    /// less, and a run of steps cannot grow without bound from Stage 1's
    /// own bias (each output's step is then `gain` times the last plus what
    /// Stage 1 adds).
    Velocity {
        /// The share of the last step the crop moves ahead, in [0, 1].
        gain: f64,
    },
}

impl SearchCentre {
    /// The search box after outputs `last` and, where there is one, the
    /// output before it (`before`): `last` with its centre moved in x and y
    /// only, its size, z and yaw kept.
    pub fn search_box(&self, last: &Box3, before: Option<&Box3>) -> Box3 {
        match (self, before) {
            (SearchCentre::Velocity { gain }, Some(b)) => {
                let mut step = last.center - b.center;
                step.z = 0.0;
                Box3::new(last.center + *gain * step, last.size, last.yaw)
            }
            _ => *last,
        }
    }
}

impl FromStr for SearchCentre {
    type Err = ParseOptionError;

    /// `last`, `velocity` (gain 1: constant velocity) or `velocity:G`
    /// (gain G, in [0, 1]).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let invalid = || ParseOptionError {
            option: "search centre",
            value: s.to_string(),
            expected: vec!["last", "velocity", "velocity:G (a gain in [0, 1])"],
        };
        match s.split_once(':') {
            None if s == "last" => Ok(SearchCentre::Last),
            None if s == "velocity" => Ok(SearchCentre::Velocity { gain: 1.0 }),
            Some(("velocity", g)) => match g.trim().parse::<f64>() {
                Ok(gain) if (0.0..=1.0).contains(&gain) => Ok(SearchCentre::Velocity { gain }),
                _ => Err(invalid()),
            },
            _ => Err(invalid()),
        }
    }
}

impl fmt::Display for SearchCentre {
    /// The name [`FromStr`] reads back.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SearchCentre::Last => write!(f, "last"),
            SearchCentre::Velocity { gain } => write!(f, "velocity:{gain}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn car(x: f64, y: f64, z: f64) -> Box3 {
        Box3::new(DVec3::new(x, y, z), DVec3::new(1.9, 4.5, 1.6), 0.3)
    }

    #[test]
    fn last_is_the_last_output() {
        let (a, b) = (car(1.0, 2.0, 0.5), car(4.0, 6.0, 0.7));
        assert_eq!(SearchCentre::Last.search_box(&b, Some(&a)), b);
        assert_eq!(SearchCentre::Last.search_box(&b, None), b);
    }

    #[test]
    fn velocity_moves_the_crop_by_a_share_of_the_last_ground_step() {
        let (a, b) = (car(1.0, 2.0, 0.5), car(4.0, 6.0, 0.7));
        let v = |gain| SearchCentre::Velocity { gain };
        let s = v(1.0).search_box(&b, Some(&a));
        assert_eq!(
            s.center,
            DVec3::new(7.0, 10.0, 0.7),
            "z is not extrapolated"
        );
        assert_eq!((s.size, s.yaw), (b.size, b.yaw));
        assert_eq!(
            v(0.5).search_box(&b, Some(&a)).center,
            DVec3::new(5.5, 8.0, 0.7)
        );
        assert_eq!(v(0.0).search_box(&b, Some(&a)), b);
        // The first frame has no step, and a held box none either.
        assert_eq!(v(1.0).search_box(&b, None), b);
        assert_eq!(v(1.0).search_box(&b, Some(&b)), b);
    }

    #[test]
    fn names_parse_and_print_back() {
        for (name, want) in [
            ("last", SearchCentre::Last),
            ("velocity", SearchCentre::Velocity { gain: 1.0 }),
            ("velocity:0.5", SearchCentre::Velocity { gain: 0.5 }),
        ] {
            assert_eq!(name.parse::<SearchCentre>(), Ok(want), "{name}");
            assert_eq!(want.to_string().parse::<SearchCentre>(), Ok(want));
        }
        for bad in [
            "cv",
            "velocity:",
            "velocity:-0.1",
            "velocity:1.5",
            "velocity:nan",
            "last:1",
        ] {
            assert!(bad.parse::<SearchCentre>().is_err(), "{bad}");
        }
    }
}
