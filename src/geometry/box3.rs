//! The oriented, upright 3D box used everywhere in trajtrack.

use glam::DVec3;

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

    /// Rotates a local vector into the parent frame: R·v.
    pub fn rotate(&self, v: DVec3) -> DVec3 {
        let (s, c) = self.yaw.sin_cos();
        DVec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
    }

    /// Moves a parent-frame point into this box's local frame: Rᵀ(p − c).
    pub fn to_local(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        let (s, c) = self.yaw.sin_cos();
        DVec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
    }
}
