//! `PointCloud`: N points of (x, y, z, intensity) in f32.

use glam::DVec3;

use super::Pose;

/// A LiDAR point cloud: N rows of (x, y, z, intensity), f32.
///
/// Non-finite rows are never stored: the constructors drop every row with a
/// NaN or ±Inf component and count them in [`PointCloud::dropped`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    points: Vec<[f32; 4]>,
    dropped: usize,
}

impl PointCloud {
    /// A cloud from rows of (x, y, z, intensity); non-finite rows are dropped
    /// and counted.
    pub fn from_points(mut points: Vec<[f32; 4]>) -> Self {
        let total = points.len();
        if !points.iter().all(|p| p.iter().all(|v| v.is_finite())) {
            points.retain(|p| p.iter().all(|v| v.is_finite()));
        }
        let dropped = total - points.len();
        Self { points, dropped }
    }

    /// A cloud from `stride`-wide little-endian f32 records, keeping the first
    /// four values of each. `bytes.len()` must be a multiple of `4·stride`
    /// (checked by the caller; a trailing partial record is ignored here).
    pub(crate) fn from_le_records(bytes: &[u8], stride: usize) -> Self {
        let record = 4 * stride;
        let points: Vec<[f32; 4]> = if stride == 4 && cfg!(target_endian = "little") {
            // Same layout as the file: one copy.
            bytemuck::pod_collect_to_vec(&bytes[..bytes.len() / record * record])
        } else {
            bytes
                .chunks_exact(record)
                .map(|rec| {
                    let head: &[u8; 16] = rec[..16].try_into().expect("record ≥ 16 bytes");
                    let v: [[u8; 4]; 4] = bytemuck::cast(*head);
                    v.map(f32::from_le_bytes)
                })
                .collect()
        };
        Self::from_points(points)
    }

    /// The single point (0, 0, 0, 0), which stands for an empty or missing cloud.
    pub fn zero_point() -> Self {
        Self {
            points: vec![[0.0; 4]],
            dropped: 0,
        }
    }

    /// The rows, (x, y, z, intensity) each.
    pub fn points(&self) -> &[[f32; 4]] {
        &self.points
    }

    /// The rows as one flat N·4 slice.
    pub fn as_flat(&self) -> &[f32] {
        self.points.as_flattened()
    }

    /// Consumes the cloud and returns its rows.
    pub fn into_points(self) -> Vec<[f32; 4]> {
        self.points
    }

    /// Number of points N.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Number of non-finite rows dropped when this cloud was built.
    pub fn dropped(&self) -> usize {
        self.dropped
    }

    /// The points kept by `keep`, with the dropped count carried over.
    pub fn filter(&self, mut keep: impl FnMut(&[f32; 4]) -> bool) -> PointCloud {
        PointCloud {
            points: self.points.iter().copied().filter(|p| keep(p)).collect(),
            dropped: self.dropped,
        }
    }

    /// Applies a rigid transform to rows 0–2 in place, rounding the way the
    /// nuScenes devkit does on its f32 array (see `rotate_f32` and
    /// `translate_f32`): rotate first, then translate. Intensity is
    /// untouched.
    pub fn transform(&mut self, pose: &Pose) {
        let m = glam::DMat3::from_quat(pose.rotation);
        let t = pose.translation.as_vec3();
        for p in &mut self.points {
            let r = translate_f32(rotate_f32(&m, *p), t);
            p[..3].copy_from_slice(&r);
        }
    }

    /// The (x, y, z) of row `i` widened to f64.
    pub fn xyz(&self, i: usize) -> DVec3 {
        let p = self.points[i];
        DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }
}

/// `np.dot(R, pts)` on an f32 array stored back into it: the product is
/// taken in f64 and rounded once to f32.
pub fn rotate_f32(m: &glam::DMat3, p: [f32; 4]) -> [f32; 3] {
    let v = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    (*m * v).as_vec3().to_array()
}

/// `pts[i] + t[i]` on an f32 array with an f64 translation: NumPy casts the
/// scalar to f32 and adds in f32.
pub fn translate_f32(p: [f32; 3], t: glam::Vec3) -> [f32; 3] {
    [p[0] + t.x, p[1] + t.y, p[2] + t.z]
}
