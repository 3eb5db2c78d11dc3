//! How far a tracklet's ground truth travels, and the share of static
//! tracklets a table reports beside its scores (a tracker that holds still
//! is exact on those).

use super::ope::TrackletRecord;
use glam::DVec3;

/// A tracklet is static when its travel ([`travel`]) is below this, m.
pub const STATIC_TRAVEL: f64 = 0.5;

/// The travel of a tracklet: the largest 3D distance between the
/// ground-truth centre of its first frame and that of any frame, m (0 for
/// fewer than two frames).
pub fn travel(record: &TrackletRecord) -> f64 {
    let center = |gt: &[f64; 7]| DVec3::new(gt[0], gt[1], gt[2]);
    let Some(first) = record.frames.first().map(|f| center(&f.gt)) else {
        return 0.0;
    };
    record
        .frames
        .iter()
        .map(|f| center(&f.gt).distance(first))
        .fold(0.0, f64::max)
}

/// Whether the tracklet is static: its ground-truth centre stays less than
/// [`STATIC_TRAVEL`] from its first-frame centre in every frame.
pub fn is_static(record: &TrackletRecord) -> bool {
    travel(record) < STATIC_TRAVEL
}

/// The number of tracklets in `records` and the share of them that are
/// static ([`is_static`]), in [0, 1] (0 when there are none).
pub fn static_share<'a>(records: impl IntoIterator<Item = &'a TrackletRecord>) -> (usize, f64) {
    let (n, still) = records.into_iter().fold((0usize, 0usize), |(n, s), r| {
        (n + 1, s + usize::from(is_static(r)))
    });
    (n, if n == 0 { 0.0 } else { still as f64 / n as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::ope::FrameRecord;
    use crate::tracker::Chosen;

    /// A tracklet whose ground-truth centres are `centers`.
    fn tracklet(centers: &[[f64; 3]]) -> TrackletRecord {
        let frames = centers
            .iter()
            .enumerate()
            .map(|(frame, &[x, y, z])| {
                let gt = [x, y, z, 1.9, 4.5, 1.6, 0.3];
                FrameRecord {
                    frame,
                    gt,
                    pred: gt,
                    local: None,
                    global: None,
                    iou: 1.0,
                    dist: 0.0,
                    chosen: Chosen::Init,
                    samples: Vec::new(),
                }
            })
            .collect();
        TrackletRecord {
            id: "t".to_string(),
            category: "Car".to_string(),
            frames,
        }
    }

    #[test]
    fn travel_is_the_largest_displacement_from_the_first_frame() {
        // Out 0.6 m (0.36² + 0.48² = 0.6²) and back: the last frame alone
        // would call it static.
        let away_and_back = tracklet(&[[1.0, 2.0, 0.5], [1.36, 2.48, 0.5], [1.0, 2.0, 0.5]]);
        assert!((travel(&away_and_back) - 0.6).abs() < 1e-12);
        assert!(!is_static(&away_and_back));
        // z counts too.
        let lifted = tracklet(&[[0.0; 3], [0.0, 0.0, 0.5]]);
        assert!((travel(&lifted) - 0.5).abs() < 1e-12);
        assert!(!is_static(&lifted), "0.5 m is not less than 0.5 m");
        let jitter = tracklet(&[[5.0, 5.0, 1.0], [5.2, 4.9, 1.0], [4.8, 5.3, 1.1]]);
        assert!(is_static(&jitter), "travel {}", travel(&jitter));
        assert_eq!(travel(&tracklet(&[[3.0; 3]])), 0.0);
        assert_eq!(travel(&tracklet(&[])), 0.0);
    }

    #[test]
    fn static_share_counts_tracklets() {
        let still = tracklet(&[[0.0; 3], [0.1, 0.0, 0.0]]);
        let moving = tracklet(&[[0.0; 3], [3.0, 0.0, 0.0]]);
        assert_eq!(
            static_share([&still, &moving, &moving, &still, &still]),
            (5, 0.6)
        );
        assert_eq!(static_share([]), (0, 0.0));
    }
}
