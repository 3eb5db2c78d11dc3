//! A Stage 1 step fed from shared sweeps: the robot case, where every
//! target crops the same sweep. The host uploads the sweeps once and names
//! each target's source rows; the GPU cuts every target's points
//! (`ops::sweep`, the same disc as [`near_box`]) into the crop's input, so
//! the step computes what [`GpuStep::write`](crate::model::step::GpuStep::write) of the host's cuts
//! computes, without the host cutting or uploading per target. A step
//! recorded with [`Stage1Spec::sweep_rows`] takes either input, frame by
//! frame.
//!
//! [`near_box`]: super::program::near_box
//! [`Stage1Spec::sweep_rows`]: super::program::Stage1Spec::sweep_rows

use super::program::{Stage1Error, Stage1Tensors};
use crate::geometry::{Box3, PointCloud};
use crate::gpu::Program;
use crate::model::step::Standalone;
use crate::ops::sweep::{MAX_SOURCE_ROWS, Source, args};

/// One target's inputs to a sweep-fed step: its reference and search
/// boxes (as in [`Stage1Item`](super::program::Stage1Item)) and the rows of
/// the sweeps buffer its previous and current frame come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepItem {
    /// The reference box (the target's previous output): the previous
    /// frame's crop and the `wlh` input.
    pub reference: Box3,
    /// The current frame's crop, which b_local is relative to.
    pub search: Box3,
    /// The previous and the current frame's source rows.
    pub sources: [Source; 2],
}

impl Stage1Tensors {
    /// Uploads one step's inputs from shared sweeps: `sweeps` (all the
    /// sweeps the items name, concatenated) and one [`SweepItem`] per
    /// target. Unused targets get empty crops. Keeps the search boxes
    /// for the step's read, which fails with [`Stage1Error::SweepOverflow`]
    /// when the items needed more rows than the step holds (then nothing
    /// ran on them: cut on the host, [`GpuStep::write`](crate::model::step::GpuStep::write)).
    pub fn write_sweeps(
        &self,
        p: &Program,
        sweeps: &[[f32; 4]],
        items: &[SweepItem],
    ) -> Result<Vec<Box3>, Stage1Error> {
        let Some(sweep) = &self.sweep else {
            return Err(Stage1Error::SweepTooLarge {
                rows: sweeps.len(),
                end: sweeps.len(),
                capacity: 0,
            });
        };
        if items.len() > self.targets {
            return Err(Stage1Error::TooManyTargets {
                given: items.len(),
                capacity: self.targets,
            });
        }
        let none = Source { first: 0, count: 0 };
        let sources: Vec<Source> = (0..self.targets)
            .flat_map(|t| items.get(t).map_or([none, none], |i| i.sources))
            .collect();
        let end = sources
            .iter()
            .map(|s| s.first as usize + s.count as usize)
            .max()
            .unwrap_or(0);
        let longest = sources.iter().map(|s| s.count as usize).max().unwrap_or(0);
        if sweeps.len() > self.sweep_rows || end > sweeps.len() || longest > MAX_SOURCE_ROWS {
            return Err(Stage1Error::SweepTooLarge {
                rows: sweeps.len(),
                end,
                capacity: self.sweep_rows,
            });
        }
        let boxes: Vec<[Box3; 2]> = items.iter().map(|i| [i.reference, i.search]).collect();
        p.write(sweep.sweeps, sweeps)?;
        p.write(sweep.sources, &sources)?;
        p.write(sweep.args, &args(longest, sources.len()))?;
        p.write(self.items, &self.crop_items(&boxes))?;
        self.write_boxes(p, &boxes)?;
        Ok(boxes.iter().map(|[_, search]| *search).collect())
    }

    /// Fails with [`Stage1Error::SweepOverflow`] when the last run's sweep
    /// gather found more rows than the step holds.
    pub(super) fn check_sweep(&self, p: &Program) -> Result<(), Stage1Error> {
        match &self.sweep {
            Some(s) if p.read::<u32>(s.flag)[0] != 0 => Err(Stage1Error::SweepOverflow {
                rows: p.read::<u32>(s.flag)[1] as usize,
                capacity: self.points,
            }),
            _ => Ok(()),
        }
    }
}

impl Standalone<'_, Stage1Tensors> {
    /// [`run_clouds`](Standalone::run_clouds) with the cut on the GPU: both
    /// clouds uploaded once, every target's source the whole cloud. The
    /// step must be recorded with room for both clouds'
    /// [`sweep_rows`](super::program::Stage1Spec::sweep_rows).
    pub fn run_sweeps(
        &mut self,
        prev: &PointCloud,
        this: &PointCloud,
        refs: &[Box3],
    ) -> Result<Vec<super::program::Stage1Output>, Stage1Error> {
        let sweeps: Vec<[f32; 4]> = prev.points().iter().chain(this.points()).copied().collect();
        let (n0, n1) = (prev.len() as u32, this.len() as u32);
        let items: Vec<SweepItem> = refs
            .iter()
            .map(|&reference| SweepItem {
                reference,
                search: reference,
                sources: [
                    Source {
                        first: 0,
                        count: n0,
                    },
                    Source {
                        first: n0,
                        count: n1,
                    },
                ],
            })
            .collect();
        let pending = self.step().write_sweeps(self.program(), &sweeps, &items)?;
        self.finish(pending)
    }
}
