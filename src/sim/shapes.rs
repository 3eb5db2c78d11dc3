//! Solid primitives the ray caster intersects: upright boxes, vertical cylinders, spheres.

use super::material::Material;
use crate::geometry::Box3;
use glam::DVec3;

/// The solid of one primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// An upright box (the crate's [`Box3`]).
    Cuboid(Box3),
    /// A vertical cylinder: axis through (`base.x`, `base.y`), from `base.z` up to `base.z + height`.
    Cylinder {
        /// Center of the bottom disc.
        base: DVec3,
        /// Radius, metres.
        radius: f64,
        /// Height, metres.
        height: f64,
    },
    /// A sphere.
    Sphere {
        /// Center.
        center: DVec3,
        /// Radius, metres.
        radius: f64,
    },
}

/// A ray hit: distance along the (unit) ray and the outward unit surface normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit.
    pub t: f64,
    /// Outward unit normal at the hit.
    pub normal: DVec3,
}

/// A shape with its material and the index of the object it belongs to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    /// The solid.
    pub shape: Shape,
    /// Surface material.
    pub material: Material,
    /// Index of the owning object (agent index, or `u32::MAX` for static scenery).
    pub owner: u32,
}

/// Owner index of static scenery.
pub const STATIC_OWNER: u32 = u32::MAX;

impl Primitive {
    /// A primitive of static scenery.
    pub fn fixed(shape: Shape, material: Material) -> Self {
        Self {
            shape,
            material,
            owner: STATIC_OWNER,
        }
    }
}

/// A primitive prepared for many ray tests: trigonometry cached, bounds known.
#[derive(Clone, Copy, Debug)]
pub struct Prepared {
    /// The primitive.
    pub primitive: Primitive,
    cos_yaw: f64,
    sin_yaw: f64,
    /// Horizontal bounding-circle center.
    pub center_xy: (f64, f64),
    /// Horizontal bounding-circle radius.
    pub radius_xy: f64,
    /// Lowest z of the solid.
    pub z_min: f64,
    /// Highest z of the solid.
    pub z_max: f64,
}

impl Prepared {
    /// Prepares a primitive.
    pub fn new(primitive: Primitive) -> Self {
        let (cos_yaw, sin_yaw, center, radius_xy, z_min, z_max) = match primitive.shape {
            Shape::Cuboid(b) => (
                b.yaw.cos(),
                b.yaw.sin(),
                b.center,
                0.5 * b.size.x.hypot(b.size.y),
                b.center.z - 0.5 * b.size.z,
                b.center.z + 0.5 * b.size.z,
            ),
            Shape::Cylinder {
                base,
                radius,
                height,
            } => (1.0, 0.0, base, radius, base.z, base.z + height),
            Shape::Sphere { center, radius } => (
                1.0,
                0.0,
                center,
                radius,
                center.z - radius,
                center.z + radius,
            ),
        };
        Self {
            primitive,
            cos_yaw,
            sin_yaw,
            center_xy: (center.x, center.y),
            radius_xy,
            z_min,
            z_max,
        }
    }

    /// Nearest hit of the ray `o + t·d` (d a unit vector) with `t` in `(t_min, t_max)`.
    pub fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        match self.primitive.shape {
            Shape::Cuboid(b) => self.intersect_cuboid(&b, o, d, t_min, t_max),
            Shape::Cylinder {
                base,
                radius,
                height,
            } => intersect_cylinder(base, radius, height, o, d, t_min, t_max),
            Shape::Sphere { center, radius } => {
                intersect_sphere(center, radius, o, d, t_min, t_max)
            }
        }
    }

    /// Slab test in the box frame; the normal comes from the entry face.
    fn intersect_cuboid(
        &self,
        b: &Box3,
        o: DVec3,
        d: DVec3,
        t_min: f64,
        t_max: f64,
    ) -> Option<Hit> {
        let (c, s) = (self.cos_yaw, self.sin_yaw);
        let r = o - b.center;
        let lo = DVec3::new(c * r.x + s * r.y, -s * r.x + c * r.y, r.z);
        let ld = DVec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
        // Local x runs along l (size.y), local y along w (size.x).
        let half = DVec3::new(0.5 * b.size.y, 0.5 * b.size.x, 0.5 * b.size.z);
        let mut t_enter = f64::NEG_INFINITY;
        let mut t_exit = f64::INFINITY;
        let mut axis = 0;
        let mut sign = 0.0;
        for k in 0..3 {
            let (ok, dk, hk) = (lo[k], ld[k], half[k]);
            if dk.abs() < 1e-15 {
                if ok.abs() > hk {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / dk;
            let (t0, t1) = ((-hk - ok) * inv, (hk - ok) * inv);
            let (near, far) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
            if near > t_enter {
                t_enter = near;
                axis = k;
                sign = -dk.signum();
            }
            t_exit = t_exit.min(far);
        }
        if t_enter > t_exit || t_enter <= t_min || t_enter >= t_max {
            return None;
        }
        let mut n_local = DVec3::ZERO;
        n_local[axis] = sign;
        let normal = DVec3::new(
            c * n_local.x - s * n_local.y,
            s * n_local.x + c * n_local.y,
            n_local.z,
        );
        Some(Hit { t: t_enter, normal })
    }
}

/// Nearest outside hit of a ray with a capped vertical cylinder.
fn intersect_cylinder(
    base: DVec3,
    radius: f64,
    height: f64,
    o: DVec3,
    d: DVec3,
    t_min: f64,
    t_max: f64,
) -> Option<Hit> {
    let (px, py) = (o.x - base.x, o.y - base.y);
    let a = d.x * d.x + d.y * d.y;
    let mut best: Option<Hit> = None;
    if a > 1e-15 {
        let bh = px * d.x + py * d.y;
        let cc = px * px + py * py - radius * radius;
        let disc = bh * bh - a * cc;
        if disc >= 0.0 {
            let t = (-bh - disc.sqrt()) / a;
            let z = o.z + t * d.z;
            if t > t_min && t < t_max && z >= base.z && z <= base.z + height {
                let normal = DVec3::new(px + t * d.x, py + t * d.y, 0.0) / radius;
                best = Some(Hit { t, normal });
            }
        }
    }
    for (z_cap, up) in [(base.z + height, 1.0), (base.z, -1.0)] {
        if d.z.abs() < 1e-15 || (o.z - z_cap) * up <= 0.0 {
            continue;
        }
        let t = (z_cap - o.z) / d.z;
        let (x, y) = (px + t * d.x, py + t * d.y);
        if t > t_min
            && t < t_max
            && x * x + y * y <= radius * radius
            && best.is_none_or(|h| t < h.t)
        {
            best = Some(Hit {
                t,
                normal: DVec3::new(0.0, 0.0, up),
            });
        }
    }
    best
}

/// Nearest outside hit of a ray with a sphere.
fn intersect_sphere(
    center: DVec3,
    radius: f64,
    o: DVec3,
    d: DVec3,
    t_min: f64,
    t_max: f64,
) -> Option<Hit> {
    let p = o - center;
    let b = p.dot(d);
    let disc = b * b - (p.length_squared() - radius * radius);
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    (t > t_min && t < t_max).then(|| Hit {
        t,
        normal: (p + d * t) / radius,
    })
}
