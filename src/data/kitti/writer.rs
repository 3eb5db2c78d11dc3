//! Writing a KITTI tracking layout from [`SceneInput`]s.

use std::fmt::Write as _;
use std::path::Path;

use super::calib::{TR_VELO_CAM, VeloToCam};
use super::label::{LabelRow, format_label_line};
use super::reader::KittiTracking;
use crate::data::bin::{KITTI_VALUES_PER_POINT, write_file, write_point_bin};
use crate::data::scene::validate_scenes;
use crate::data::{DataError, SceneInput};

/// An idealised Tr_velo_cam (velodyne x forward, y left, z up → camera
/// x right, y down, z forward), as in docs/data-and-metrics.md §8.8.
pub const IDEAL_TR_VELO_CAM: [f64; 12] = [
    0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, -0.08, 1.0, 0.0, 0.0, -0.27,
];

/// How to lay the scenes out.
#[derive(Clone, Debug, PartialEq)]
pub struct KittiWriteOptions {
    /// Sequence number of the first scene; scene i becomes sequence
    /// `first_sequence + i` (19 puts two scenes in the Test split).
    pub first_sequence: u32,
    /// Row-major 3×4 velodyne → camera matrix written as `Tr_velo_cam`.
    pub tr_velo_cam: [f64; 12],
}

impl Default for KittiWriteOptions {
    fn default() -> Self {
        Self {
            first_sequence: 0,
            tr_velo_cam: IDEAL_TR_VELO_CAM,
        }
    }
}

/// Writes `scenes` under `root` (the `training/` folder) as
/// `velodyne/SSSS/FFFFFF.bin` (points as given, sensor frame),
/// `label_02/SSSS.txt` and `calib/SSSS.txt`. Frame f of a scene is KITTI
/// frame f. Boxes are moved from global into the sensor frame with the
/// frame's poses, then into camera coordinates; the sensor poses must keep
/// boxes upright. Only Car, Van, Pedestrian and Cyclist can be written.
pub fn write_dataset(
    root: &Path,
    scenes: &[SceneInput],
    options: &KittiWriteOptions,
) -> Result<(), DataError> {
    validate_scenes(scenes)?;
    let layout = KittiTracking::new(root);
    let velo = VeloToCam::from_rows(&options.tr_velo_cam, Path::new("<KittiWriteOptions>"))?;
    for (i, scene) in scenes.iter().enumerate() {
        let seq = options.first_sequence + i as u32;
        let mut labels = String::new();
        for (f, frame) in scene.frames.iter().enumerate() {
            let global_to_sensor = frame.sensor_to_global().inverse();
            for b in &frame.boxes {
                let kind = b
                    .category
                    .kitti_type()
                    .ok_or(DataError::UnsupportedCategory {
                        format: "KITTI",
                        category: b.category,
                    })?;
                let local =
                    global_to_sensor
                        .apply_box(&b.bbox)
                        .map_err(|source| DataError::BadBox {
                            location: format!(
                                "scene {:?} frame {f} instance {}",
                                scene.name, b.instance_id
                            ),
                            source,
                        })?;
                let (location, rotation_y) = velo.velo_to_label(&local);
                let row = LabelRow {
                    line: 0,
                    frame: f as u32,
                    track_id: b.instance_id as i64,
                    kind: kind.to_string(),
                    truncated: 0.0,
                    occluded: 0.0,
                    alpha: -10.0,
                    bbox_2d: [0.0; 4],
                    height: local.h(),
                    width: local.w(),
                    length: local.l(),
                    location,
                    rotation_y,
                };
                labels.push_str(&format_label_line(&row));
                labels.push('\n');
            }
            write_point_bin(
                &layout.velodyne_path(seq, f as u32),
                &frame.points,
                KITTI_VALUES_PER_POINT,
            )?;
        }
        write_file(&layout.label_path(seq), labels.as_bytes())?;
        write_file(
            &layout.calib_path(seq),
            calib_text(&options.tr_velo_cam).as_bytes(),
        )?;
    }
    Ok(())
}

/// A calibration file with identity-like projections, an identity R_rect and
/// the given Tr_velo_cam, in the KITTI tracking key style.
fn calib_text(tr_velo_cam: &[f64; 12]) -> String {
    let projection = [
        721.5377, 0.0, 609.5593, 0.0, 0.0, 721.5377, 172.854, 0.0, 0.0, 0.0, 1.0, 0.0,
    ];
    let mut out = String::new();
    let line = |out: &mut String, key: &str, values: &[f64]| {
        let _ = write!(out, "{key}");
        for v in values {
            let _ = write!(out, " {v:e}");
        }
        out.push('\n');
    };
    for key in ["P0:", "P1:", "P2:", "P3:"] {
        line(&mut out, key, &projection);
    }
    line(
        &mut out,
        "R_rect",
        &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    );
    line(&mut out, TR_VELO_CAM, tr_velo_cam);
    line(
        &mut out,
        "Tr_imu_velo",
        &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    );
    out
}
