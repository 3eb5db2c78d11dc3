//! The zero-motion baseline: every frame's box is the first-frame box.
//!
//! No model, no points and no ground truth after frame 0: it scores what
//! holding still scores, the floor a tracker has to beat (on a parked object
//! it is exact).

use super::{BatchTracker, Chosen, Slots, StepOutput, UnknownSlot};
use crate::geometry::{Box3, PointCloud};

/// Holds each slot's first-frame box.
#[derive(Clone, Debug, Default)]
pub struct ZeroTracker {
    slots: Slots<Box3>,
}

impl BatchTracker for ZeroTracker {
    type Error = UnknownSlot;

    fn label(&self) -> String {
        "zero motion (first box held)".to_string()
    }

    fn start(
        &mut self,
        slot: usize,
        _key: u64,
        first: &Box3,
        _cloud: &PointCloud,
    ) -> Result<(), UnknownSlot> {
        self.slots.start(slot, *first);
        Ok(())
    }

    /// The held box for every input: it is the (zero-)motion model's
    /// estimate, so it is reported as `global` and chosen as such.
    fn step(&mut self, inputs: &[(usize, &PointCloud)]) -> Result<Vec<StepOutput>, UnknownSlot> {
        inputs
            .iter()
            .map(|&(slot, _)| {
                let held = *self.slots.get_mut(slot)?;
                Ok(StepOutput {
                    pred: held,
                    local: None,
                    global: Some(held),
                    chosen: Chosen::Global,
                    samples: Vec::new(),
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn holds_each_slots_first_box_whatever_the_points() {
        let a = Box3::new(DVec3::new(1.0, 2.0, 0.5), DVec3::new(1.9, 4.5, 1.6), 0.3);
        let b = Box3::new(DVec3::new(-7.0, 0.0, 0.9), DVec3::splat(0.7), -1.0);
        let cloud = PointCloud::from_points(vec![[30.0, 30.0, 0.0, 1.0]; 5]);
        let empty = PointCloud::default();
        let mut zero = ZeroTracker::default();
        zero.start(2, 0, &a, &cloud).unwrap();
        zero.start(0, 1, &b, &empty).unwrap();
        for _ in 0..3 {
            let out = zero.step(&[(2, &cloud), (0, &empty)]).unwrap();
            assert_eq!((out[0].pred, out[0].global), (a, Some(a)));
            assert_eq!((out[1].pred, out[1].chosen), (b, Chosen::Global));
        }
        zero.start(2, 0, &b, &cloud).unwrap();
        assert_eq!(zero.step(&[(2, &cloud)]).unwrap()[0].pred, b, "restarted");
        assert!(zero.step(&[(1, &cloud)]).is_err(), "never started");
        assert!(zero.step(&[(9, &cloud)]).is_err(), "out of range");
    }
}
