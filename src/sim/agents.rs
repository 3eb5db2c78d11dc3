//! Agent categories: size and speed distributions, and composite body shapes.

use super::material::Material;
use super::shapes::{Primitive, Shape};
use crate::geometry::Box3;
use glam::DVec3;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The kind of a simulated road user.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum AgentKind {
    /// Passenger car.
    Car,
    /// Rigid truck, or the tractor unit of a truck with a trailer.
    Truck,
    /// Rigid bus.
    Bus,
    /// Semi-trailer, towed by a truck.
    Trailer,
    /// Adult pedestrian.
    Pedestrian,
    /// Bicycle with its rider.
    Cyclist,
}

/// Draws from N(mean, sd) clamped to [lo, hi].
fn clamped_normal(rng: &mut impl Rng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    // `Normal::new` only fails for a negative or non-finite sd; all callers pass constants.
    let normal = Normal::new(mean, sd).unwrap_or_else(|_| unreachable!("constant sd"));
    normal.sample(rng).clamp(lo, hi)
}

/// Draws a size (w, l, h) typical of `kind` (nuScenes annotation statistics).
pub fn sample_size(kind: AgentKind, rng: &mut impl Rng) -> DVec3 {
    let (w, l, h) = match kind {
        AgentKind::Car => (
            (1.95, 0.12, 1.6, 2.2),
            (4.6, 0.4, 3.6, 5.5),
            (1.68, 0.17, 1.4, 2.2),
        ),
        AgentKind::Truck => (
            (2.5, 0.2, 2.1, 2.9),
            (7.0, 1.4, 5.0, 10.5),
            (2.9, 0.35, 2.3, 3.8),
        ),
        AgentKind::Bus => (
            (2.9, 0.1, 2.6, 3.2),
            (11.2, 0.9, 9.0, 13.0),
            (3.4, 0.2, 3.0, 3.9),
        ),
        AgentKind::Trailer => (
            (2.8, 0.15, 2.4, 3.1),
            (11.0, 1.8, 6.0, 13.6),
            (3.6, 0.3, 2.8, 4.1),
        ),
        AgentKind::Pedestrian => (
            (0.67, 0.09, 0.45, 0.9),
            (0.73, 0.12, 0.5, 1.0),
            (1.76, 0.11, 1.45, 2.0),
        ),
        AgentKind::Cyclist => (
            (0.62, 0.08, 0.5, 0.8),
            (1.75, 0.12, 1.5, 2.0),
            (1.65, 0.1, 1.4, 1.9),
        ),
    };
    DVec3::new(
        clamped_normal(rng, w.0, w.1, w.2, w.3),
        clamped_normal(rng, l.0, l.1, l.2, l.3),
        clamped_normal(rng, h.0, h.1, h.2, h.3),
    )
}

/// Draws a preferred cruise speed (m/s) typical of `kind` in city traffic.
pub fn sample_speed(kind: AgentKind, rng: &mut impl Rng) -> f64 {
    match kind {
        AgentKind::Car => clamped_normal(rng, 10.5, 2.5, 5.0, 16.0),
        AgentKind::Truck | AgentKind::Trailer => clamped_normal(rng, 8.5, 1.8, 4.0, 13.0),
        AgentKind::Bus => clamped_normal(rng, 8.0, 1.5, 4.0, 11.0),
        AgentKind::Cyclist => clamped_normal(rng, 4.5, 1.0, 2.5, 7.0),
        AgentKind::Pedestrian => clamped_normal(rng, 1.35, 0.2, 0.7, 2.0),
    }
}

/// Looks a vehicle's paint reflectance up from a random draw.
pub fn sample_paint(rng: &mut impl Rng) -> f64 {
    // Dark, mid and light paints.
    [0.08, 0.15, 0.25, 0.35, 0.5, 0.65][rng.random_range(0..6)]
}

/// Appearance of one agent, fixed for its lifetime.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Appearance {
    /// Paint reflectance (vehicles) or clothing reflectance (people).
    pub reflectance: f64,
    /// Whether a truck carries a cargo box (false for the tractor of a trailer).
    pub cargo: bool,
}

/// Builds the composite solid of an agent whose annotation box is `b` (box bottom on the
/// ground). `gait` is the walking phase in radians (pedestrians only). Every part lies inside `b`.
pub fn body(kind: AgentKind, b: &Box3, look: Appearance, gait: f64, owner: u32) -> Vec<Primitive> {
    let (w, l, h) = (b.size.x, b.size.y, b.size.z);
    let paint = Material::Paint(look.reflectance);
    let mut parts = Builder {
        b,
        owner,
        parts: Vec::with_capacity(8),
    };
    match kind {
        AgentKind::Car => {
            parts.wheels(w, 0.62, l / 2.0 - 0.85);
            let belt = 0.58 * h;
            parts.cuboid((0.0, 0.0), (w, l), (0.3, belt), paint);
            let cabin_l = 0.52 * l;
            parts.cuboid(
                (-0.06 * l, 0.0),
                (0.86 * w, cabin_l),
                (belt, h - 0.06),
                Material::Glass,
            );
            parts.cuboid((-0.06 * l, 0.0), (0.86 * w, cabin_l), (h - 0.06, h), paint);
        }
        AgentKind::Truck => {
            let cab_l = 2.3_f64.min(0.45 * l);
            parts.wheels(w, 0.9, l / 2.0 - 1.2);
            parts.cuboid(
                (l / 2.0 - cab_l / 2.0, 0.0),
                (w, cab_l),
                (0.5, 0.85 * h),
                paint,
            );
            parts.cuboid(
                (l / 2.0 - cab_l - 0.1, 0.0),
                (w * 0.9, 0.2),
                (0.5, 0.8 * h),
                Material::Glass,
            );
            if look.cargo && l - cab_l > 1.0 {
                let cargo_l = l - cab_l - 0.3;
                parts.cuboid(
                    (-l / 2.0 + cargo_l / 2.0, 0.0),
                    (w, cargo_l),
                    (1.0, h),
                    Material::Paint(0.45),
                );
                parts.cuboid((0.0, 0.0), (0.8 * w, l - 0.2), (0.45, 1.0), Material::Metal);
            }
        }
        AgentKind::Bus => {
            parts.wheels(w, 0.95, l / 2.0 - 2.3);
            parts.cuboid((0.0, 0.0), (w, l), (0.3, 0.42 * h), paint);
            parts.cuboid(
                (0.0, 0.0),
                (w - 0.04, l - 0.04),
                (0.42 * h, 0.86 * h),
                Material::Glass,
            );
            parts.cuboid((0.0, 0.0), (w, l), (0.86 * h, h), paint);
        }
        AgentKind::Trailer => {
            parts.cuboid((0.0, 0.0), (w, l), (1.15, h), Material::Paint(0.45));
            parts.cuboid(
                (-l / 4.0, 0.0),
                (0.8 * w, l / 2.0 - 0.2),
                (0.45, 1.15),
                Material::Metal,
            );
            for x in [-l / 2.0 + 1.0, -l / 2.0 + 2.1] {
                for y in [-(w / 2.0 - 0.15), w / 2.0 - 0.15] {
                    parts.cuboid((x, y), (0.3, 0.9), (0.0, 0.9), Material::Rubber);
                }
            }
            parts.cuboid(
                (l / 2.0 - 2.0, 0.0),
                (0.8 * w, 0.2),
                (0.0, 1.15),
                Material::Metal,
            );
        }
        AgentKind::Pedestrian => {
            let stride = 0.22 * gait.sin();
            let leg_r = 0.07_f64.min(w / 6.0);
            for (side, swing) in [(1.0, stride), (-1.0, -stride)] {
                parts.cylinder((swing, side * 0.1), leg_r, (0.0, 0.47 * h), Material::Cloth);
            }
            let torso_r = (0.19_f64).min(0.45 * w.min(l));
            parts.cylinder(
                (0.0, 0.0),
                torso_r,
                (0.47 * h, 0.82 * h),
                Material::Paint(look.reflectance),
            );
            for (side, swing) in [(1.0, -stride), (-1.0, stride)] {
                parts.cylinder(
                    (0.5 * swing, side * (torso_r + 0.05)),
                    0.045,
                    (0.47 * h, 0.8 * h),
                    Material::Cloth,
                );
            }
            let head_r = 0.1;
            parts.sphere((0.0, 0.0), head_r, h - head_r, Material::Cloth);
        }
        AgentKind::Cyclist => {
            let wheel = 0.68_f64.min(0.4 * l);
            for x in [l / 2.0 - wheel / 2.0, -l / 2.0 + wheel / 2.0] {
                parts.cuboid((x, 0.0), (0.06, wheel), (0.0, wheel), Material::Rubber);
            }
            parts.cuboid(
                (0.0, 0.0),
                (0.08, l - 2.0 * wheel + 0.3),
                (0.35, 0.9),
                Material::Metal,
            );
            for side in [1.0, -1.0] {
                parts.cylinder((0.05, side * 0.13), 0.065, (0.35, 0.95), Material::Cloth);
            }
            parts.cylinder(
                (-0.1, 0.0),
                0.18,
                (0.95, h - 0.25),
                Material::Paint(look.reflectance),
            );
            parts.sphere((0.05, 0.0), 0.11, h - 0.12, Material::Cloth);
        }
    }
    parts.parts
}

/// Places parts given in the agent box's frame (x forward, y left, z up from the box bottom).
struct Builder<'a> {
    b: &'a Box3,
    owner: u32,
    parts: Vec<Primitive>,
}

impl Builder<'_> {
    fn world(&self, x: f64, y: f64, z_from_bottom: f64) -> DVec3 {
        let bottom = self.b.center.z - 0.5 * self.b.size.z;
        let xy = self.b.rotate(DVec3::new(x, y, 0.0));
        DVec3::new(
            self.b.center.x + xy.x,
            self.b.center.y + xy.y,
            bottom + z_from_bottom,
        )
    }

    /// An upright part box with center (x, y), size (w, l) and height interval [z0, z1].
    fn cuboid(
        &mut self,
        (x, y): (f64, f64),
        (w, l): (f64, f64),
        (z0, z1): (f64, f64),
        material: Material,
    ) {
        let center = self.world(x, y, 0.5 * (z0 + z1));
        let shape = Shape::Cuboid(Box3::new(center, DVec3::new(w, l, z1 - z0), self.b.yaw));
        self.parts.push(Primitive {
            shape,
            material,
            owner: self.owner,
        });
    }

    fn cylinder(
        &mut self,
        (x, y): (f64, f64),
        radius: f64,
        (z0, z1): (f64, f64),
        material: Material,
    ) {
        let base = self.world(x, y, z0);
        self.parts.push(Primitive {
            shape: Shape::Cylinder {
                base,
                radius,
                height: z1 - z0,
            },
            material,
            owner: self.owner,
        });
    }

    fn sphere(&mut self, (x, y): (f64, f64), radius: f64, z: f64, material: Material) {
        let center = self.world(x, y, z);
        self.parts.push(Primitive {
            shape: Shape::Sphere { center, radius },
            material,
            owner: self.owner,
        });
    }

    /// Four wheels of diameter `d` at x = ±`axle_x`, flush with the box sides.
    fn wheels(&mut self, w: f64, d: f64, axle_x: f64) {
        for x in [axle_x, -axle_x] {
            for y in [w / 2.0 - 0.13, -(w / 2.0 - 0.13)] {
                self.cuboid((x, y), (0.26, d), (0.0, d), Material::Rubber);
            }
        }
    }
}
