//! Frames fed from one sweep shared by every target (the robot case,
//! [`Tracker`](crate::tracker::Tracker)): the sweep is uploaded once and the
//! GPU cuts every target's previous and current crop from it (the sweep
//! gather, `ops::sweep`) instead of the host cutting and uploading each.
//! The crops are the host's own cuts
//! ([`near_box`](crate::model::stage1::program::near_box)), so the boxes are those
//! of [`TrajTrackBatch::propose`] on the same sweep; a frame whose crops
//! need more point rows than the program holds is cut on the host instead,
//! where the point budget subsamples.

use super::{Prev, Proposal, TrackerError, TrajTrackBatch, check_cloud};
use crate::geometry::{Box3, PointCloud};
use crate::model::stage1::sweep::SweepItem;
use crate::ops::sweep::{MAX_SOURCE_ROWS, Source};
use crate::ops::variant::KernelVariant;
use crate::tracker::local::{LocalProposer, LocalSizes};
use crate::tracker::refine::Decision;
use std::sync::Arc;
use std::time::Instant;

impl<P: LocalProposer> TrajTrackBatch<'_, P> {
    /// Whether frames on one shared sweep are best cut on the GPU on this
    /// device: with the `tiled` kernels (hardware adapters). On lavapipe
    /// the host's cut is the faster (the gather's workgroups run on the
    /// same CPU cores), so [`Tracker::step`](crate::tracker::Tracker::step)
    /// cuts there.
    pub fn prefers_sweep_cut(&self) -> bool {
        self.gpu.kernel_variant == KernelVariant::Tiled
    }

    /// [`propose`](Self::propose) for `slots`, all on the one `cloud`:
    /// one upload of the cloud (and of each slot's previous sweep, once
    /// however many slots share it), the crops cut on the GPU.
    pub fn propose_sweep(
        &mut self,
        slots: &[usize],
        cloud: &PointCloud,
    ) -> Result<Vec<Proposal>, TrackerError> {
        let t0 = Instant::now();
        check_cloud(cloud)?;
        let frame = slots
            .iter()
            .map(|&slot| self.slot_frame(slot))
            .collect::<Result<Vec<_>, _>>()?;
        // The sweeps buffer: this cloud, then each previous frame once.
        let sweep = Arc::new(cloud.points().to_vec());
        let mut sweeps: Vec<[f32; 4]> = Vec::with_capacity(2 * sweep.len());
        let this = append_source(&mut sweeps, &sweep);
        let mut shared: Vec<(*const Vec<[f32; 4]>, Source)> = Vec::new();
        let mut items = Vec::with_capacity(slots.len());
        for (&slot, f) in slots.iter().zip(&frame) {
            let s = self.slots[slot].as_ref().expect("checked");
            let prev = match &s.prev {
                Prev::Cut(points) => append_source(&mut sweeps, points),
                Prev::Sweep(sweep) => match shared.iter().find(|(at, _)| *at == Arc::as_ptr(sweep))
                {
                    Some(&(_, source)) => source,
                    None => {
                        let source = append_source(&mut sweeps, sweep);
                        shared.push((Arc::as_ptr(sweep), source));
                        source
                    }
                },
            };
            items.push(SweepItem {
                reference: f.reference,
                search: f.search,
                sources: [prev, this],
            });
        }
        let longest = items
            .iter()
            .flat_map(|i| i.sources)
            .map(|s| s.count as usize);
        self.sweep = Some(sweep);
        if longest.max().unwrap_or(0) <= MAX_SOURCE_ROWS && self.reserve_sweep_rows(sweeps.len()) {
            let dropped = vec![0; slots.len()];
            let written = self.run_frame(t0, &frame, &dropped, |local, t, p| {
                local.write_sweeps(t, p, &sweeps, &items)
            })?;
            if let Some(proposals) = written {
                self.cut_on_gpu = true;
                return Ok(proposals);
            }
        }
        // Too many rows for the program or one dispatch: cut on the host.
        let inputs: Vec<(usize, &PointCloud)> = slots.iter().map(|&s| (s, cloud)).collect();
        self.propose(&inputs)
    }

    /// One frame of `slots` on the shared `cloud`: [`propose_sweep`](Self::propose_sweep),
    /// the configured refinement, and each output committed
    /// ([`commit_sweep`](Self::commit_sweep)).
    pub fn step_sweep(
        &mut self,
        slots: &[usize],
        cloud: &PointCloud,
    ) -> Result<Vec<(Proposal, Decision)>, TrackerError> {
        let proposals = self.propose_sweep(slots, cloud)?;
        let t = Instant::now();
        let mut out = Vec::with_capacity(slots.len());
        for (p, &slot) in proposals.into_iter().zip(slots) {
            let d = p.decide(&self.config);
            self.commit_sweep(slot, d.pred, p.crop_points[1])?;
            out.push((p, d));
        }
        self.timings.fusion_ms += t.elapsed().as_secs_f64() * 1e3;
        Ok(out)
    }

    /// [`commit`](Self::commit) for a frame of
    /// [`propose_sweep`](Self::propose_sweep): `pred` becomes `slot`'s output
    /// and the last proposed sweep its previous frame, kept once for every
    /// slot committed with it.
    pub fn commit_sweep(
        &mut self,
        slot: usize,
        pred: Box3,
        current_points: u32,
    ) -> Result<(), TrackerError> {
        self.check_slot(slot, true)?;
        let sweep = self.sweep.clone().ok_or(TrackerError::NoSweep)?;
        self.record_output(slot, pred, Prev::Sweep(sweep), current_points);
        Ok(())
    }

    /// Makes room for `rows` sweep rows (the next power of two), rebuilding
    /// the program when it holds fewer. False when the larger program does
    /// not fit the adapter (the old one stays).
    fn reserve_sweep_rows(&mut self, rows: usize) -> bool {
        let sizes = self.sizes();
        if rows <= sizes.sweep_rows {
            return true;
        }
        let sweep_rows = rows.next_power_of_two();
        self.rebuild(LocalSizes {
            sweep_rows,
            ..sizes
        })
        .is_ok()
    }
}

/// Appends `points` to the sweeps buffer and returns their rows.
fn append_source(sweeps: &mut Vec<[f32; 4]>, points: &[[f32; 4]]) -> Source {
    let first = sweeps.len() as u32;
    sweeps.extend_from_slice(points);
    Source {
        first,
        count: points.len() as u32,
    }
}
