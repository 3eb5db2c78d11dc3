//! The oriented, upright 3D box used everywhere in trajtrack.
//!
//! Conventions follow `docs/data-and-metrics.md` §1.1: size is (w, l, h),
//! local axes are x forward along l, y left along w, z up along h, and the
//! orientation is a yaw about +z. Quaternions are (w, x, y, z), Hamilton.

use glam::DVec3;

use super::GeometryError;

/// Corner sign pattern along local x (length), docs/data-and-metrics.md §1.1.
const SIGN_X: [f64; 8] = [1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0];
/// Corner sign pattern along local y (width), docs/data-and-metrics.md §1.1.
const SIGN_Y: [f64; 8] = [1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0];
/// Corner sign pattern along local z (height), docs/data-and-metrics.md §1.1.
const SIGN_Z: [f64; 8] = [1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0];

/// Indices of the bottom corners, in ring order (a closed simple polygon).
pub const BOTTOM_CORNERS: [usize; 4] = [2, 3, 7, 6];

/// Largest |x|, |y| component (after normalisation) a quaternion may have
/// and still count as a rotation about z only.
const UPRIGHT_TOLERANCE: f64 = 1e-6;

/// An upright 3D box: geometric center, size (w, l, h) in nuScenes order and
/// yaw about +z. Local axes: x forward along l, y left along w, z up along h.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Box3 {
    /// Geometric center.
    pub center: DVec3,
    /// Size as (w, l, h).
    pub size: DVec3,
    /// Rotation about +z, radians.
    pub yaw: f64,
}

impl Box3 {
    /// A box from its center, its (w, l, h) size and its yaw.
    pub fn new(center: DVec3, size: DVec3, yaw: f64) -> Self {
        Self { center, size, yaw }
    }

    /// A box from a center, a (w, l, h) size and a (w, x, y, z) quaternion.
    ///
    /// The quaternion is normalised first; its yaw is taken with the
    /// pyquaternion formula atan2(2(wz − xy), 1 − 2(y² + z²)). Fails on
    /// non-finite values, a zero quaternion, a negative size, or a
    /// quaternion that is not a rotation about z.
    pub fn from_quaternion(center: DVec3, size: DVec3, q: [f64; 4]) -> Result<Self, GeometryError> {
        let yaw = yaw_of_quaternion(q)?;
        Self::new(center, size, yaw).validated()
    }

    /// Returns the box if every field is finite and the size is non-negative.
    pub fn validated(self) -> Result<Self, GeometryError> {
        let finite = self.center.is_finite() && self.size.is_finite() && self.yaw.is_finite();
        if !finite {
            return Err(GeometryError::NonFinite(self));
        }
        if self.size.min_element() < 0.0 {
            return Err(GeometryError::NegativeSize(self));
        }
        Ok(self)
    }

    /// Width (along local y).
    pub fn w(&self) -> f64 {
        self.size.x
    }

    /// Length (along local x).
    pub fn l(&self) -> f64 {
        self.size.y
    }

    /// Height (along local z).
    pub fn h(&self) -> f64 {
        self.size.z
    }

    /// Volume w·l·h.
    pub fn volume(&self) -> f64 {
        self.size.x * self.size.y * self.size.z
    }

    /// The orientation as a (w, x, y, z) quaternion: (cos θ/2, 0, 0, sin θ/2).
    pub fn quaternion(&self) -> [f64; 4] {
        let (s, c) = (0.5 * self.yaw).sin_cos();
        [c, 0.0, 0.0, s]
    }

    /// Rotates a local vector into the parent frame: R·v.
    pub fn rotate(&self, v: DVec3) -> DVec3 {
        let (s, c) = self.yaw.sin_cos();
        rotate_z(s, c, v)
    }

    /// Moves a parent-frame point into this box's local frame: Rᵀ(p − c).
    pub fn to_local(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        let (s, c) = self.yaw.sin_cos();
        DVec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
    }

    /// Moves a local point of this box into the parent frame: R·p + c.
    pub fn to_parent(&self, p: DVec3) -> DVec3 {
        self.rotate(p) + self.center
    }

    /// The eight corners, corner k = R·(sₓl/2, s_y w/2, s_z h/2) + c with the
    /// sign order of docs/data-and-metrics.md §1.1; corners 0–3 are the front face.
    pub fn corners(&self) -> [DVec3; 8] {
        self.scaled_corners(1.0)
    }

    /// The corners of this box with its size multiplied by `factor`.
    pub fn scaled_corners(&self, factor: f64) -> [DVec3; 8] {
        let half = self.size * (0.5 * factor);
        let (s, c) = self.yaw.sin_cos();
        std::array::from_fn(|k| {
            let local = DVec3::new(SIGN_X[k] * half.y, SIGN_Y[k] * half.x, SIGN_Z[k] * half.z);
            rotate_z(s, c, local) + self.center
        })
    }

    /// This box expressed in `reference`'s local frame:
    /// c′ = R_Bᵀ(c − c_B), yaw′ = yaw − yaw_B, size unchanged.
    pub fn in_frame_of(&self, reference: &Box3) -> Box3 {
        Box3::new(
            reference.to_local(self.center),
            self.size,
            self.yaw - reference.yaw,
        )
    }

    /// The box moved by a local offset, `getOffsetBB(B, (dx, dy, dz, dθ),
    /// degrees=True, use_z=True)`: center = c + R·d, yaw = yaw + dθ (degrees),
    /// size unchanged. The translation is not rotated by dθ.
    pub fn offset(&self, d: DVec3, dtheta_degrees: f64) -> Box3 {
        Box3::new(
            self.center + self.rotate(d),
            self.size,
            self.yaw + dtheta_degrees.to_radians(),
        )
    }

    /// The signed angle of the orientation (a training label), wrap₍₋π,π₎(2·atan2(|v|, w))
    /// times the z-component of the unit axis: the yaw wrapped to [−π, π).
    pub fn signed_angle(&self) -> f64 {
        let [w, _, _, z] = self.quaternion();
        if z == 0.0 {
            return 0.0;
        }
        let angle = wrap_pi(2.0 * z.abs().atan2(w));
        angle * z.signum()
    }
}

/// R_z·v for a rotation with the given sine and cosine.
fn rotate_z(s: f64, c: f64, v: DVec3) -> DVec3 {
    DVec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// Wraps an angle into [−π, π).
fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (a + PI).rem_euclid(TAU) - PI
}

/// The yaw of a (w, x, y, z) quaternion after normalisation, with the
/// pyquaternion formula. Fails unless it is finite, non-zero and a rotation
/// about z only.
pub fn yaw_of_quaternion(q: [f64; 4]) -> Result<f64, GeometryError> {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !norm.is_finite() || norm == 0.0 {
        return Err(GeometryError::BadQuaternion(q));
    }
    let [w, x, y, z] = q.map(|v| v / norm);
    if x.abs() > UPRIGHT_TOLERANCE || y.abs() > UPRIGHT_TOLERANCE {
        return Err(GeometryError::NotUpright(q));
    }
    Ok((2.0 * (w * z - x * y)).atan2(1.0 - 2.0 * (y * y + z * z)))
}
