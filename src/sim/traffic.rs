//! Populates the street with agents: the ego vehicle, lane traffic (with trucks towing
//! trailers), turning vehicles, cyclists, parked vehicles and pedestrians.

use super::agents::{AgentKind, sample_size, sample_speed};
use super::difficulty::DifficultyParams;
use super::layout::{self, BIKE_LANE, INNER_LANE, LANE_WIDTH, OUTER_LANE, Street, WALK_BAND};
use super::motion::{AgentPlan, Drive, Motion, Walk};
use super::route::Route;
use glam::{DVec2, DVec3};
use rand::Rng;
use rand_distr::{Distribution, Exp};

/// The agents of a scene and the routes they follow. Agent 0 is the ego vehicle.
pub struct Traffic {
    /// Agents in priority order (earlier agents win overlap conflicts).
    pub plans: Vec<AgentPlan>,
    /// Route table referenced by [`Drive::route`].
    pub routes: Vec<Route>,
}

/// Builds the traffic of a scene lasting `duration` seconds.
pub fn populate(
    street: &Street,
    params: &DifficultyParams,
    duration: f64,
    rng: &mut impl Rng,
) -> Traffic {
    let mut t = Traffic {
        plans: Vec::new(),
        routes: Vec::new(),
    };
    let reach = 16.0 * duration + 100.0;
    let (lo, hi) = (street.x_min - reach, street.x_max + reach);
    // Routes 0–3: eastbound inner/outer, westbound inner/outer; 4–5: bike lanes.
    for (y, east) in [
        (-INNER_LANE, true),
        (-OUTER_LANE, true),
        (INNER_LANE, false),
        (OUTER_LANE, false),
    ] {
        t.routes.push(lane_route(y, east, lo, hi));
    }
    for (y, east) in [(-BIKE_LANE, true), (BIKE_LANE, false)] {
        t.routes.push(lane_route(y, east, lo, hi));
    }
    ego(&mut t, duration, rng);
    lane_traffic(&mut t, params, (lo, hi), duration, rng);
    cyclists(&mut t, params, (lo, hi), rng);
    parked(&mut t, street, params, rng);
    pedestrians(&mut t, street, params, rng);
    turning(&mut t, street, duration, rng);
    t
}

fn lane_route(y: f64, east: bool, lo: f64, hi: f64) -> Route {
    let (a, b) = if east { (lo, hi) } else { (hi, lo) };
    Route::straight(DVec2::new(a, y), DVec2::new(b, y))
}

/// Arc length along an east- or westbound lane route at street-frame x.
fn s_at(route: &Route, x: f64) -> f64 {
    let start = route.point(0.0).x;
    (x - start).abs()
}

fn stops(duration: f64, chance: f64, rng: &mut impl Rng) -> Vec<(f64, f64)> {
    if rng.random::<f64>() < chance {
        vec![(
            rng.random_range(0.0..duration.max(1.0)),
            rng.random_range(3.0..9.0),
        )]
    } else {
        Vec::new()
    }
}

fn ego(t: &mut Traffic, duration: f64, rng: &mut impl Rng) {
    let route = &t.routes[0];
    let drive = Drive {
        route: 0,
        start_s: s_at(route, 0.0),
        lanes: vec![0.0],
        cruise: rng.random_range(5.0..11.0),
        stops: stops(duration, 0.3, rng),
        lane_change_rate: 0.0,
    };
    t.plans.push(AgentPlan {
        kind: AgentKind::Car,
        size: DVec3::new(1.9, 4.6, 1.6),
        motion: Motion::Drive(drive),
    });
}

fn lane_traffic(
    t: &mut Traffic,
    p: &DifficultyParams,
    (lo, hi): (f64, f64),
    duration: f64,
    rng: &mut impl Rng,
) {
    let gap = Exp::new(1.0 / p.traffic_gap).unwrap_or_else(|_| unreachable!("positive gap"));
    for route in 0..4 {
        let outer = route % 2 == 1;
        let lanes = vec![0.0, if outer { LANE_WIDTH } else { -LANE_WIDTH }];
        let east = route < 2;
        let mut x = lo + 60.0;
        while x < hi - 60.0 {
            let roll: f64 = rng.random();
            let (kind, trailer) = match roll {
                r if r < 0.76 => (AgentKind::Car, false),
                r if r < 0.86 => (AgentKind::Truck, false),
                r if r < 0.93 => (AgentKind::Bus, false),
                _ => (AgentKind::Truck, true),
            };
            let mut size = sample_size(kind, rng);
            if trailer {
                size.y = rng.random_range(5.5..6.5);
            }
            let trailer_size = trailer.then(|| sample_size(AgentKind::Trailer, rng));
            let total = size.y + trailer_size.map_or(0.0, |s| s.y + 0.4);
            // The head of the unit is at the front when driving east, at the back otherwise.
            let head_x = if east {
                x + total - 0.5 * size.y
            } else {
                x + 0.5 * size.y
            };
            let near_ego = route == 0 && (head_x - 0.0).abs() < 0.5 * total + 15.0;
            if !near_ego {
                let cruise = sample_speed(kind, rng);
                let drive = Drive {
                    route,
                    start_s: s_at(&t.routes[route], head_x),
                    lanes: if matches!(kind, AgentKind::Car) {
                        lanes.clone()
                    } else {
                        vec![0.0]
                    },
                    cruise,
                    stops: stops(duration, 0.25, rng),
                    lane_change_rate: 1.0 / 15.0,
                };
                let tractor = t.plans.len();
                t.plans.push(AgentPlan {
                    kind,
                    size,
                    motion: Motion::Drive(drive),
                });
                if let Some(size) = trailer_size {
                    t.plans.push(AgentPlan {
                        kind: AgentKind::Trailer,
                        size,
                        motion: Motion::Towed { tractor },
                    });
                }
            }
            x += total + 6.0 + gap.sample(rng);
        }
    }
}

fn cyclists(t: &mut Traffic, p: &DifficultyParams, (lo, hi): (f64, f64), rng: &mut impl Rng) {
    for route in [4, 5] {
        let n = (p.cyclists_per_100m * (hi - lo) / 100.0).round() as usize;
        for _ in 0..n {
            let x = rng.random_range(lo + 60.0..hi - 60.0);
            let drive = Drive {
                route,
                start_s: s_at(&t.routes[route], x),
                lanes: vec![0.0],
                cruise: sample_speed(AgentKind::Cyclist, rng),
                stops: Vec::new(),
                lane_change_rate: 0.0,
            };
            let size = sample_size(AgentKind::Cyclist, rng);
            t.plans.push(AgentPlan {
                kind: AgentKind::Cyclist,
                size,
                motion: Motion::Drive(drive),
            });
        }
    }
}

fn parked(t: &mut Traffic, street: &Street, p: &DifficultyParams, rng: &mut impl Rng) {
    for (pos, yaw, room) in layout::parking_slots(street, rng, p.parked_fill) {
        let roll: f64 = rng.random();
        let kind = match roll {
            r if r < 0.85 => AgentKind::Car,
            r if r < 0.95 => AgentKind::Truck,
            _ => AgentKind::Trailer,
        };
        let mut size = sample_size(kind, rng);
        if size.y > room && kind == AgentKind::Car {
            size.y = room;
        }
        // Long vehicles take a second slot: the next slot may be rejected for overlap.
        t.plans.push(AgentPlan {
            kind,
            size,
            motion: Motion::Parked { pos, yaw },
        });
    }
}

fn pedestrians(t: &mut Traffic, street: &Street, p: &DifficultyParams, rng: &mut impl Rng) {
    for (x0, x1) in street.frontage_segments() {
        for side in [1.0, -1.0] {
            let n = (p.pedestrians_per_100m * (x1 - x0) / 100.0).round() as usize;
            let (a, b) = (side * WALK_BAND.0, side * WALK_BAND.1);
            let y_range = (a.min(b), a.max(b));
            for _ in 0..n {
                let start = DVec2::new(
                    rng.random_range(x0 + 1.0..x1 - 1.0),
                    rng.random_range(y_range.0..y_range.1),
                );
                let walk = Walk {
                    start,
                    x_range: (x0 + 0.5, x1 - 0.5),
                    y_range,
                    cruise: sample_speed(AgentKind::Pedestrian, rng),
                };
                let size = sample_size(AgentKind::Pedestrian, rng);
                t.plans.push(AgentPlan {
                    kind: AgentKind::Pedestrian,
                    size,
                    motion: Motion::Walk(walk),
                });
            }
        }
    }
}

/// Vehicles that turn at the crossing: right turns in from the side street, left turns out of
/// the main road. They come last, so they are the ones dropped when they would collide.
fn turning(t: &mut Traffic, street: &Street, duration: f64, rng: &mut impl Rng) {
    let cx = street.cross_x;
    let far = layout::SIDE_STREET_REACH + 600.0;
    let turns: [(DVec2, DVec2, DVec2, f64); 4] = [
        // Southbound outer → westbound outer (right turn).
        (
            DVec2::new(cx - OUTER_LANE, far),
            DVec2::new(cx - OUTER_LANE, OUTER_LANE),
            DVec2::new(cx - far, OUTER_LANE),
            6.0,
        ),
        // Northbound outer → eastbound outer (right turn).
        (
            DVec2::new(cx + OUTER_LANE, -far),
            DVec2::new(cx + OUTER_LANE, -OUTER_LANE),
            DVec2::new(cx + far, -OUTER_LANE),
            6.0,
        ),
        // Eastbound inner → northbound inner (left turn).
        (
            DVec2::new(street.x_min - 300.0, -INNER_LANE),
            DVec2::new(cx + INNER_LANE, -INNER_LANE),
            DVec2::new(cx + INNER_LANE, far),
            9.0,
        ),
        // Westbound inner → southbound inner (left turn).
        (
            DVec2::new(street.x_max + 300.0, INNER_LANE),
            DVec2::new(cx - INNER_LANE, INNER_LANE),
            DVec2::new(cx - INNER_LANE, -far),
            9.0,
        ),
    ];
    for (a, corner, b, radius) in turns {
        let route = t.routes.len();
        t.routes.push(Route::filleted(&[a, corner, b], radius));
        let corner_s = a.distance(corner);
        for _ in 0..6 {
            let kind = if rng.random::<f64>() < 0.85 {
                AgentKind::Car
            } else {
                AgentKind::Truck
            };
            let cruise = sample_speed(kind, rng).min(9.0);
            // Reach the corner some time during the scene.
            let ahead = rng.random_range(0.2..0.9) * duration * cruise;
            let drive = Drive {
                route,
                start_s: (corner_s - ahead).max(0.0),
                lanes: vec![0.0],
                cruise,
                stops: Vec::new(),
                lane_change_rate: 0.0,
            };
            let size = sample_size(kind, rng);
            t.plans.push(AgentPlan {
                kind,
                size,
                motion: Motion::Drive(drive),
            });
        }
    }
}
