//! The street: a four-lane road along the street-frame x axis crossed by a side street, with
//! bike lanes, parking lanes, curbs, sidewalks, poles, trees, bushes, walls and buildings.

use super::difficulty::DifficultyParams;
use super::ground::Ground;
use super::material::Material;
use super::shapes::{Primitive, Shape};
use crate::geometry::Box3;
use glam::{DVec2, DVec3};
use rand::Rng;

/// Lane width, metres.
pub const LANE_WIDTH: f64 = 3.5;
/// Distance of the inner lane centres from the road axis.
pub const INNER_LANE: f64 = 0.5 * LANE_WIDTH;
/// Distance of the outer lane centres from the road axis.
pub const OUTER_LANE: f64 = 1.5 * LANE_WIDTH;
/// Bike-lane centre offset.
pub const BIKE_LANE: f64 = 7.5;
/// Parking-lane centre offset.
const PARKING_LANE: f64 = 9.3;
/// Curb offset.
const CURB: f64 = 10.4;
/// Walkable sidewalk band (offsets).
pub const WALK_BAND: (f64, f64) = (11.5, 12.9);
/// Offset of the tree and pole line behind the walkable band.
const TREE_LINE: f64 = 13.7;
/// Offset of the building line (façades start here or behind it).
const FACADE: f64 = 14.4;
/// How far the side street reaches on each side of the main road.
pub const SIDE_STREET_REACH: f64 = 90.0;

/// The street's extent along the road.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Street {
    /// Start of the built-up main road, street-frame x.
    pub x_min: f64,
    /// End of the built-up main road.
    pub x_max: f64,
    /// x of the side-street axis.
    pub cross_x: f64,
}

impl Street {
    /// The main-road x intervals that have frontage (the crossing excluded).
    pub fn frontage_segments(&self) -> [(f64, f64); 2] {
        [
            (self.x_min, self.cross_x - FACADE),
            (self.cross_x + FACADE, self.x_max),
        ]
    }
}

/// A straight frontage: positions are given as (along, offset) from `origin`, along `axis`,
/// with `outward` pointing from the road towards the buildings.
struct Frontage {
    origin: DVec2,
    axis: DVec2,
    outward: DVec2,
    length: f64,
}

impl Frontage {
    fn at(&self, along: f64, offset: f64) -> DVec2 {
        self.origin + self.axis * along + self.outward * offset
    }
    fn yaw(&self) -> f64 {
        self.axis.to_angle()
    }
}

/// All frontages of the street: both sides of both main-road segments and of both side-street arms.
fn frontages(street: &Street) -> Vec<Frontage> {
    let mut out = Vec::new();
    for (x0, x1) in street.frontage_segments() {
        for side in [1.0, -1.0] {
            out.push(Frontage {
                origin: DVec2::new(x0, 0.0),
                axis: DVec2::X,
                outward: DVec2::new(0.0, side),
                length: x1 - x0,
            });
        }
    }
    for arm in [1.0, -1.0] {
        for side in [1.0, -1.0] {
            out.push(Frontage {
                origin: DVec2::new(street.cross_x, arm * FACADE),
                axis: DVec2::new(0.0, arm),
                outward: DVec2::new(side, 0.0),
                length: SIDE_STREET_REACH - FACADE,
            });
        }
    }
    out
}

/// Parking slots (center, heading) along every frontage, with traffic-direction headings.
pub fn parking_slots(street: &Street, rng: &mut impl Rng, fill: f64) -> Vec<(DVec2, f64, f64)> {
    let mut slots = Vec::new();
    for f in frontages(street) {
        // Vehicles park heading with the traffic on their side (right-hand traffic).
        let heading = if f.axis.perp_dot(f.outward) < 0.0 {
            f.yaw()
        } else {
            f.yaw() + std::f64::consts::PI
        };
        let mut a = rng.random_range(3.0..8.0);
        while a < f.length - 8.0 {
            let slot_len = rng.random_range(6.0..7.5);
            if rng.random::<f64>() < fill {
                slots.push((
                    f.at(a + 0.5 * slot_len, PARKING_LANE),
                    heading,
                    slot_len - 0.8,
                ));
            }
            a += slot_len;
        }
    }
    slots
}

/// Static scenery: curbs, poles, trees, bushes, walls and buildings.
pub fn scenery(
    street: &Street,
    ground: &Ground,
    params: &DifficultyParams,
    rng: &mut impl Rng,
) -> Vec<Primitive> {
    let mut out = Vec::new();
    for f in frontages(street) {
        curbs(&f, ground, &mut out);
        poles_and_trees(&f, ground, params, rng, &mut out);
        buildings(&f, ground, rng, &mut out);
    }
    out
}

/// Ground-standing upright box with footprint (along-length, depth) centred at `c`.
fn footing_box(
    ground: &Ground,
    c: DVec2,
    yaw: f64,
    (len, depth): (f64, f64),
    height: f64,
    sink: f64,
) -> Box3 {
    let base = ground.height(c) - sink;
    Box3::new(
        DVec3::new(c.x, c.y, base + 0.5 * (height + sink)),
        DVec3::new(depth, len, height + sink),
        yaw,
    )
}

fn curbs(f: &Frontage, ground: &Ground, out: &mut Vec<Primitive>) {
    let seg: f64 = 5.0;
    let mut a = 0.0;
    while a < f.length {
        let len = seg.min(f.length - a);
        let c = f.at(a + 0.5 * len, CURB + 0.15);
        let b = footing_box(ground, c, f.yaw(), (len, 0.3), 0.15, 0.05);
        out.push(Primitive::fixed(Shape::Cuboid(b), Material::Concrete));
        a += seg;
    }
}

fn poles_and_trees(
    f: &Frontage,
    ground: &Ground,
    params: &DifficultyParams,
    rng: &mut impl Rng,
    out: &mut Vec<Primitive>,
) {
    let mut a = rng.random_range(2.0..10.0);
    while a < f.length - 2.0 {
        let p = f.at(a, TREE_LINE);
        let z = ground.height(p);
        if rng.random::<f64>() < 0.3 {
            let height = rng.random_range(4.0..9.0);
            let base = DVec3::new(p.x, p.y, z - 0.1);
            out.push(Primitive::fixed(
                Shape::Cylinder {
                    base,
                    radius: 0.12,
                    height,
                },
                Material::Metal,
            ));
        } else if rng.random::<f64>() < params.tree_fill {
            let trunk = rng.random_range(3.0..4.5);
            let base = DVec3::new(p.x, p.y, z - 0.1);
            out.push(Primitive::fixed(
                Shape::Cylinder {
                    base,
                    radius: rng.random_range(0.12..0.25),
                    height: trunk + 0.1,
                },
                Material::Bark,
            ));
            for _ in 0..rng.random_range(2..4) {
                let r: f64 = rng.random_range(1.2..2.3);
                let jitter = DVec2::new(rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6));
                let c = p + jitter;
                let center = DVec3::new(c.x, c.y, z + trunk + 0.7 * r);
                out.push(Primitive::fixed(
                    Shape::Sphere { center, radius: r },
                    Material::Foliage,
                ));
            }
        }
        a += rng.random_range(8.0..20.0);
    }
}

fn buildings(f: &Frontage, ground: &Ground, rng: &mut impl Rng, out: &mut Vec<Primitive>) {
    let mut a = rng.random_range(0.0..6.0);
    while a < f.length - 4.0 {
        let len = rng.random_range(8.0..35.0_f64).min(f.length - a);
        let setback = rng.random_range(0.0..3.0);
        if rng.random::<f64>() < 0.2 {
            // A wall or fence with bushes in front of it instead of a building.
            let c = f.at(a + 0.5 * len, FACADE + setback + 0.1);
            let b = footing_box(
                ground,
                c,
                f.yaw(),
                (len, 0.2),
                rng.random_range(1.0..2.2),
                0.2,
            );
            out.push(Primitive::fixed(Shape::Cuboid(b), Material::Concrete));
            let mut s = a + 1.0;
            while s < a + len - 1.0 {
                let r = rng.random_range(0.5..1.1);
                let p = f.at(s, FACADE + setback - r * 0.8);
                let center = DVec3::new(p.x, p.y, ground.height(p) + 0.6 * r);
                out.push(Primitive::fixed(
                    Shape::Sphere { center, radius: r },
                    Material::Foliage,
                ));
                s += rng.random_range(1.0..4.0);
            }
        } else {
            let depth = rng.random_range(8.0..20.0);
            let c = f.at(a + 0.5 * len, FACADE + setback + 0.5 * depth);
            let b = footing_box(
                ground,
                c,
                f.yaw(),
                (len, depth),
                rng.random_range(4.0..25.0),
                1.0,
            );
            out.push(Primitive::fixed(Shape::Cuboid(b), Material::Concrete));
        }
        a += len + rng.random_range(0.0..8.0);
    }
}
