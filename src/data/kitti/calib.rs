//! KITTI tracking `calib/SSSS.txt` (docs/data-and-metrics.md §4.1) and the camera → velodyne box
//! conversion (docs/data-and-metrics.md §4.2).

use std::path::Path;

use glam::{DMat4, DVec3, DVec4};

use super::label::LabelRow;
use crate::data::DataError;
use crate::geometry::Box3;

/// The calibration entries that reshape to 3×4 (P0:–P3:, Tr_velo_cam,
/// Tr_imu_velo). Other lines — R_rect with its 9 values, dates — are dropped
/// exactly as the reference does, so R_rect is never applied (**QUIRK**).
#[derive(Clone, Debug, PartialEq)]
pub struct KittiCalib {
    /// (key as written, e.g. `P2:` or `Tr_velo_cam`; row-major 3×4 values).
    pub entries: Vec<(String, [f64; 12])>,
}

/// The key of the velodyne → camera transform.
pub const TR_VELO_CAM: &str = "Tr_velo_cam";

impl KittiCalib {
    /// The row-major 3×4 matrix stored under `key`, if any (the last wins).
    pub fn get(&self, key: &str) -> Option<&[f64; 12]> {
        self.entries
            .iter()
            .rev()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v)
    }
}

/// Parses a calibration file: each line "KEY v…"; lines whose values are
/// not exactly 12 numbers are skipped (the reference's reshape(3, 4)).
pub fn parse_calib(text: &str) -> KittiCalib {
    let entries = text
        .lines()
        .filter_map(|line| {
            let mut cols = line.split_whitespace();
            let key = cols.next()?;
            let values: Vec<f64> = cols.map(str::parse).collect::<Result<_, _>>().ok()?;
            let m: [f64; 12] = values.try_into().ok()?;
            Some((key.to_string(), m))
        })
        .collect();
    KittiCalib { entries }
}

/// Velodyne → camera transform T = [Tr_velo_cam; 0 0 0 1] and its inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VeloToCam {
    /// T.
    pub forward: DMat4,
    /// T⁻¹.
    pub inverse: DMat4,
}

impl VeloToCam {
    /// The transform of a row-major 3×4 matrix. Fails if it is not finite
    /// or not invertible; `path` names the file in the error.
    pub fn from_rows(m: &[f64; 12], path: &Path) -> Result<Self, DataError> {
        let forward = DMat4::from_cols_array(&[
            m[0], m[4], m[8], 0.0, m[1], m[5], m[9], 0.0, m[2], m[6], m[10], 0.0, m[3], m[7],
            m[11], 1.0,
        ]);
        let det = forward.determinant();
        if !det.is_finite() || det.abs() < 1e-12 {
            return Err(DataError::Calib {
                path: path.to_path_buf(),
                message: format!("{TR_VELO_CAM} is not invertible (det = {det})"),
            });
        }
        Ok(Self {
            forward,
            inverse: forward.inverse(),
        })
    }

    /// The transform of a parsed file's `Tr_velo_cam`.
    pub fn from_calib(calib: &KittiCalib, path: &Path) -> Result<Self, DataError> {
        let m = calib.get(TR_VELO_CAM).ok_or_else(|| DataError::Calib {
            path: path.to_path_buf(),
            message: format!("no {TR_VELO_CAM} line with 12 numbers"),
        })?;
        Self::from_rows(m, path)
    }

    /// A label row's box in the velodyne frame (docs/data-and-metrics.md §4.2):
    /// center_cam = (x, y − h/2, z), c_velo = (T⁻¹·[center_cam; 1])₀..₂,
    /// wlh = (width, length, height), yaw = −(ry + π/2).
    /// Fails on a non-finite or negative-size box.
    pub fn label_to_velo(&self, row: &LabelRow, path: &Path) -> Result<Box3, DataError> {
        let [x, y, z] = row.location;
        let cam = DVec4::new(x, y - row.height / 2.0, z, 1.0);
        let c = (self.inverse * cam).truncate();
        let size = DVec3::new(row.width, row.length, row.height);
        let yaw = -(row.rotation_y + std::f64::consts::FRAC_PI_2);
        Box3::new(c, size, yaw)
            .validated()
            .map_err(|source| DataError::BadBox {
                location: format!("{}:{}", path.display(), row.line),
                source,
            })
    }

    /// The inverse of [`VeloToCam::label_to_velo`]: the bottom center in
    /// camera coordinates and rotation_y of a velodyne-frame box.
    pub fn velo_to_label(&self, b: &Box3) -> ([f64; 3], f64) {
        let cam = (self.forward * b.center.extend(1.0)).truncate();
        let ry = -b.yaw - std::f64::consts::FRAC_PI_2;
        let ry =
            (ry + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        ([cam.x, cam.y + b.h() / 2.0, cam.z], ry)
    }
}
