//! Rigid poses (translation + unit quaternion), as nuScenes stores them.

use glam::{DQuat, DVec3};

use super::{Box3, GeometryError, yaw_of_quaternion};

/// A rigid transform p′ = R(q)·p + t, e.g. sensor→ego or ego→global.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Translation t.
    pub translation: DVec3,
    /// Unit rotation quaternion.
    pub rotation: DQuat,
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose {
        translation: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
    };

    /// A pose from a translation and a (w, x, y, z) quaternion, normalised.
    /// Fails on non-finite values or a zero quaternion.
    pub fn from_wxyz(translation: [f64; 3], q: [f64; 4]) -> Result<Self, GeometryError> {
        let t = DVec3::from_array(translation);
        let [w, x, y, z] = q;
        let quat = DQuat::from_xyzw(x, y, z, w);
        let len = quat.length();
        if !t.is_finite() || !len.is_finite() || len == 0.0 {
            return Err(GeometryError::BadPose { translation, q });
        }
        Ok(Self {
            translation: t,
            rotation: quat / len,
        })
    }

    /// A pose that translates by `t` and turns by `yaw` about +z.
    pub fn from_yaw(translation: DVec3, yaw: f64) -> Self {
        Self {
            translation,
            rotation: DQuat::from_rotation_z(yaw),
        }
    }

    /// The rotation as (w, x, y, z).
    pub fn wxyz(&self) -> [f64; 4] {
        let q = self.rotation;
        [q.w, q.x, q.y, q.z]
    }

    /// Applies the pose to a point: R·p + t.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose {
        let r = self.rotation.conjugate();
        Pose {
            translation: -(r * self.translation),
            rotation: r,
        }
    }

    /// The composition `self ∘ inner`: first `inner`, then `self`.
    pub fn compose(&self, inner: &Pose) -> Pose {
        Pose {
            translation: self.apply(inner.translation),
            rotation: (self.rotation * inner.rotation).normalize(),
        }
    }

    /// Applies the pose to a box: center ← R·c + t, orientation ← q ⊗ q_box.
    /// Fails with [`GeometryError::NotUpright`] if the result is not a
    /// rotation about z only (the pose tilts the box).
    pub fn apply_box(&self, b: &Box3) -> Result<Box3, GeometryError> {
        let q = self.rotation * DQuat::from_rotation_z(b.yaw);
        let yaw = yaw_of_quaternion([q.w, q.x, q.y, q.z])?;
        Ok(Box3::new(self.apply(b.center), b.size, yaw))
    }
}
