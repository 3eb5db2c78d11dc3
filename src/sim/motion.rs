//! Agent motion: kinematic bicycle vehicles with car following (IDM), lane changes and
//! stop-and-go; towed trailers; pedestrians with a heading random walk towards goals.
//! Finally, agents that would overlap an earlier agent at any step are rejected.

use super::agents::AgentKind;
use super::route::Route;
use glam::{DVec2, DVec3};
use parry2d_f64::math::{Isometry, Vector};
use parry2d_f64::shape::Cuboid;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Integration step of the motion simulation, seconds.
pub(super) const SIM_DT: f64 = 0.05;
/// Maximum vehicle acceleration, m/s².
const MAX_ACCEL: f64 = 2.5;
/// Maximum vehicle braking, m/s².
const MAX_BRAKE: f64 = 8.0;
/// Maximum steering angle, radians.
const MAX_STEER: f64 = 0.6;
/// Maximum steering rate, radians per second.
const MAX_STEER_RATE: f64 = 0.7;
/// Maximum pedestrian acceleration, m/s².
const MAX_WALK_ACCEL: f64 = 1.2;
/// Maximum pedestrian turn rate, rad/s.
const MAX_WALK_TURN: f64 = 2.0;

/// Pose and speed of an agent at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentState {
    /// Horizontal center position (street frame).
    pub pos: DVec2,
    /// Heading, radians.
    pub yaw: f64,
    /// Forward speed, m/s.
    pub speed: f64,
    /// Walking phase, radians (pedestrians; 0 otherwise).
    pub gait: f64,
}

/// A vehicle that follows a route.
#[derive(Clone, Debug, PartialEq)]
pub struct Drive {
    /// Index of the route in the route table.
    pub route: usize,
    /// Starting arc length along the route.
    pub start_s: f64,
    /// Lateral offsets (left of the route) the vehicle may use; the first is the start lane.
    pub lanes: Vec<f64>,
    /// Preferred cruise speed, m/s.
    pub cruise: f64,
    /// Stop events: (start time, duration) in seconds.
    pub stops: Vec<(f64, f64)>,
    /// Rate of lane-change attempts, per second.
    pub lane_change_rate: f64,
}

/// A pedestrian confined to a sidewalk band.
#[derive(Clone, Debug, PartialEq)]
pub struct Walk {
    /// Start position.
    pub start: DVec2,
    /// Walkable band: x range.
    pub x_range: (f64, f64),
    /// Walkable band: y range.
    pub y_range: (f64, f64),
    /// Preferred walking speed, m/s.
    pub cruise: f64,
}

/// How an agent moves.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// Does not move.
    Parked {
        /// Position.
        pos: DVec2,
        /// Heading.
        yaw: f64,
    },
    /// Follows a route.
    Drive(Drive),
    /// Hitched behind the agent `tractor` (which must come earlier in the list).
    Towed {
        /// Index of the towing agent.
        tractor: usize,
    },
    /// Walks on a sidewalk.
    Walk(Walk),
}

/// An agent to simulate: its kind, size (w, l, h) and motion.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentPlan {
    /// Category.
    pub kind: AgentKind,
    /// Size (w, l, h).
    pub size: DVec3,
    /// Motion model and parameters.
    pub motion: Motion,
}

/// Gap between a tractor's rear and its trailer's front, metres.
const HITCH_GAP: f64 = 0.4;

/// Internal per-agent controller state.
#[derive(Clone, Copy, Debug, Default)]
struct Control {
    steer: f64,
    s_hint: f64,
    lane: usize,
    stop_at: Option<f64>,
    goal: DVec2,
    heading_noise: f64,
    pause_until: f64,
}

/// Simulates `plans` for `steps` steps of [`SIM_DT`]; returns the state of every agent at
/// every step (`steps + 1` states each, the first being the start).
pub fn simulate(
    plans: &[AgentPlan],
    routes: &[Route],
    steps: usize,
    rng: &mut impl Rng,
) -> Vec<Vec<AgentState>> {
    let mut states: Vec<AgentState> = Vec::with_capacity(plans.len());
    let mut controls: Vec<Control> = Vec::with_capacity(plans.len());
    for plan in plans {
        let (state, control) = initial(plan, plans, routes, &states, rng);
        states.push(state);
        controls.push(control);
    }
    let mut history: Vec<Vec<AgentState>> = states.iter().map(|s| vec![*s]).collect();
    // Who can be a leader on the road (parked vehicles stand outside the lanes), and who
    // walks.
    let movers: Vec<usize> = (0..plans.len())
        .filter(|&j| matches!(plans[j].motion, Motion::Drive(_) | Motion::Towed { .. }))
        .collect();
    let walkers: Vec<usize> = (0..plans.len())
        .filter(|&j| matches!(plans[j].motion, Motion::Walk(_)))
        .collect();
    for k in 0..steps {
        let t = k as f64 * SIM_DT;
        let prev = states.clone();
        for i in 0..plans.len() {
            states[i] = match &plans[i].motion {
                Motion::Parked { .. } => prev[i],
                Motion::Drive(d) => {
                    let ctx = Context {
                        plans,
                        prev: &prev,
                        others: &movers,
                        t,
                    };
                    drive_step(i, d, routes, &ctx, &mut controls[i], rng)
                }
                Motion::Towed { tractor } => {
                    tow_step(&plans[*tractor], &states[*tractor], &plans[i], &prev[i])
                }
                Motion::Walk(w) => {
                    let ctx = Context {
                        plans,
                        prev: &prev,
                        others: &walkers,
                        t,
                    };
                    walk_step(i, w, &ctx, &mut controls[i], rng)
                }
            };
        }
        for (h, s) in history.iter_mut().zip(&states) {
            h.push(*s);
        }
    }
    history
}

fn initial(
    plan: &AgentPlan,
    plans: &[AgentPlan],
    routes: &[Route],
    earlier: &[AgentState],
    rng: &mut impl Rng,
) -> (AgentState, Control) {
    let mut control = Control::default();
    let state = match &plan.motion {
        Motion::Parked { pos, yaw } => AgentState {
            pos: *pos,
            yaw: *yaw,
            speed: 0.0,
            gait: 0.0,
        },
        Motion::Drive(d) => {
            let route = &routes[d.route];
            let tangent = route.tangent(d.start_s);
            control.s_hint = d.start_s;
            AgentState {
                pos: route.point(d.start_s) + tangent.perp() * d.lanes[0],
                yaw: tangent.to_angle(),
                speed: d.cruise * rng.random_range(0.8..1.0),
                gait: 0.0,
            }
        }
        Motion::Towed { tractor } => {
            // Placed straight behind the tractor; the tractor is always earlier in the list.
            let lead = earlier[*tractor];
            let dir = DVec2::from_angle(lead.yaw);
            let back = 0.5 * plan.size.y + HITCH_GAP + 0.5 * plans[*tractor].size.y;
            AgentState {
                pos: lead.pos - dir * back,
                yaw: lead.yaw,
                speed: lead.speed,
                gait: 0.0,
            }
        }
        Motion::Walk(w) => {
            control.goal = walk_goal(w, w.start, rng.random_bool(0.5), rng);
            let yaw = (control.goal - w.start).to_angle();
            let speed = w.cruise * rng.random_range(0.5..1.0);
            AgentState {
                pos: w.start,
                yaw,
                speed,
                gait: rng.random_range(0.0..std::f64::consts::TAU),
            }
        }
    };
    (state, control)
}

/// Trailer kinematics: the hitch sits behind the tractor; the trailer yaw relaxes towards the
/// tractor's at rate v / L, L being the hitch-to-axle distance.
fn tow_step(
    tractor: &AgentPlan,
    lead: &AgentState,
    plan: &AgentPlan,
    prev: &AgentState,
) -> AgentState {
    let hitch = lead.pos - DVec2::from_angle(lead.yaw) * (0.5 * tractor.size.y + HITCH_GAP);
    let axle = (plan.size.y - 1.5).max(2.0);
    let yaw = prev.yaw + lead.speed / axle * wrap(lead.yaw - prev.yaw).sin() * SIM_DT;
    let pos = hitch - DVec2::from_angle(yaw) * (0.5 * plan.size.y);
    AgentState {
        pos,
        yaw,
        speed: (pos - prev.pos).length() / SIM_DT,
        gait: 0.0,
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI { r - t } else { r }
}

/// Nearest agent ahead in the corridor of agent `i`: (gap, speed along i's heading).
fn leader(i: usize, ctx: &Context, horizon: f64) -> Option<(f64, f64)> {
    let (plans, prev) = (ctx.plans, ctx.prev);
    let me = &prev[i];
    let (w, l) = (plans[i].size.x, plans[i].size.y);
    let (s, c) = me.yaw.sin_cos();
    let mut best: Option<(f64, f64)> = None;
    for &j in ctx.others {
        let other = &prev[j];
        if j == i {
            continue;
        }
        if matches!(plans[j].motion, Motion::Towed { tractor } if tractor == i) {
            continue;
        }
        let d = other.pos - me.pos;
        let ahead = c * d.x + s * d.y;
        if ahead <= 0.0 || ahead > horizon {
            continue;
        }
        let side = -s * d.x + c * d.y;
        let rel = wrap(other.yaw - me.yaw);
        let (rs, rc) = rel.sin_cos();
        let half_long = 0.5 * (rc.abs() * plans[j].size.y + rs.abs() * plans[j].size.x);
        let half_lat = 0.5 * (rs.abs() * plans[j].size.y + rc.abs() * plans[j].size.x);
        if side.abs() > 0.5 * w + half_lat + 0.4 {
            continue;
        }
        let gap = ahead - 0.5 * l - half_long;
        if best.is_none_or(|(g, _)| gap < g) {
            best = Some((gap, other.speed * rc));
        }
    }
    best
}

/// Intelligent-driver-model acceleration towards `cruise` behind an optional leader.
fn idm(speed: f64, cruise: f64, lead: Option<(f64, f64)>) -> f64 {
    let free = 1.0 - (speed / cruise.max(0.1)).powi(4);
    let interaction = lead.map_or(0.0, |(gap, lead_speed)| {
        let desired = 2.5
            + (speed * 1.3 + speed * (speed - lead_speed) / (2.0 * (MAX_ACCEL * 3.0_f64).sqrt()))
                .max(0.0);
        (desired / gap.max(0.1)).powi(2)
    });
    (MAX_ACCEL * (free - interaction)).clamp(-MAX_BRAKE, MAX_ACCEL)
}

/// What one agent's step sees of the others.
struct Context<'a> {
    plans: &'a [AgentPlan],
    /// Everyone's state at the previous step.
    prev: &'a [AgentState],
    /// The agents that may interact with this one (road users, or pedestrians).
    others: &'a [usize],
    /// Time of the previous step, seconds.
    t: f64,
}

fn drive_step(
    i: usize,
    d: &Drive,
    routes: &[Route],
    ctx: &Context,
    ctl: &mut Control,
    rng: &mut impl Rng,
) -> AgentState {
    let (plans, prev, t) = (ctx.plans, ctx.prev, ctx.t);
    let me = prev[i];
    let route = &routes[d.route];
    let s = route.project(me.pos, ctl.s_hint);
    ctl.s_hint = s;
    // Stop-and-go: a virtual obstacle at a comfortable braking distance.
    let stopping = d.stops.iter().any(|&(t0, len)| t >= t0 && t < t0 + len);
    if stopping && ctl.stop_at.is_none() {
        ctl.stop_at = Some(s + me.speed * me.speed / 3.0 + 4.0 + 0.5 * plans[i].size.y);
    } else if !stopping {
        ctl.stop_at = None;
    }
    let mut lead = leader(i, ctx, 60.0);
    if let Some(stop) = ctl.stop_at {
        let gap = stop - s - 0.5 * plans[i].size.y;
        if lead.is_none_or(|(g, _)| gap < g) {
            lead = Some((gap, 0.0));
        }
    }
    let accel = idm(me.speed, d.cruise.min(curve_speed_limit(route, s)), lead);
    let speed = (me.speed + accel * SIM_DT).max(0.0);
    // Lane changes, when the target lane is free around us.
    if d.lanes.len() > 1 && rng.random::<f64>() < d.lane_change_rate * SIM_DT {
        let target = (ctl.lane + 1) % d.lanes.len();
        let shift = route.tangent(s).perp() * (d.lanes[target] - d.lanes[ctl.lane]);
        let free = prev.iter().enumerate().all(|(j, o)| {
            j == i || {
                let rel = o.pos - (me.pos + shift);
                let along = rel.dot(DVec2::from_angle(me.yaw));
                let across = rel.perp_dot(DVec2::from_angle(me.yaw)).abs();
                across > 2.0 || !(-20.0..30.0).contains(&along)
            }
        });
        if free {
            ctl.lane = target;
        }
    }
    // Pure pursuit on the (offset) route.
    let wheelbase = 0.6 * plans[i].size.y;
    let look = (4.0 + 0.9 * me.speed).max(5.0);
    let target = route.point(s + look) + route.tangent(s + look).perp() * d.lanes[ctl.lane];
    let rel = target - me.pos;
    let (sy, cy) = me.yaw.sin_cos();
    let (lx, ly) = (cy * rel.x + sy * rel.y, -sy * rel.x + cy * rel.y);
    let curvature = 2.0 * ly / (lx * lx + ly * ly).max(1e-6);
    let steer_target = (curvature * wheelbase).atan().clamp(-MAX_STEER, MAX_STEER);
    let max_change = MAX_STEER_RATE * SIM_DT;
    ctl.steer += (steer_target - ctl.steer).clamp(-max_change, max_change);
    let mean_speed = 0.5 * (me.speed + speed);
    let yaw_rate = mean_speed * ctl.steer.tan() / wheelbase;
    let mid_yaw = me.yaw + 0.5 * yaw_rate * SIM_DT;
    AgentState {
        pos: me.pos + DVec2::from_angle(mid_yaw) * (mean_speed * SIM_DT),
        yaw: wrap(me.yaw + yaw_rate * SIM_DT),
        speed,
        gait: 0.0,
    }
}

/// Lateral acceleration allowed in curves, m/s².
const MAX_LATERAL: f64 = 3.0;
/// Deceleration planned for before curves, m/s².
const CURVE_BRAKE: f64 = 2.0;

/// The speed from which the curves of the next 40 m can be taken at [`MAX_LATERAL`] after
/// braking at [`CURVE_BRAKE`].
fn curve_speed_limit(route: &Route, s: f64) -> f64 {
    (0..=20)
        .map(|k| {
            let d = 2.0 * k as f64;
            let turn =
                wrap(route.tangent(s + d + 1.0).to_angle() - route.tangent(s + d - 1.0).to_angle());
            let curvature = turn.abs() / 2.0;
            (MAX_LATERAL / curvature.max(1e-6) + 2.0 * CURVE_BRAKE * d).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

/// A new walking goal 10–40 m along the band from `from`, forwards or backwards.
fn walk_goal(w: &Walk, from: DVec2, forward: bool, rng: &mut impl Rng) -> DVec2 {
    let dist = rng.random_range(10.0..40.0);
    let mut x = from.x + if forward { dist } else { -dist };
    if x > w.x_range.1 || x < w.x_range.0 {
        x = from.x - (x - from.x);
    }
    DVec2::new(
        x.clamp(w.x_range.0, w.x_range.1),
        rng.random_range(w.y_range.0..w.y_range.1),
    )
}

fn walk_step(
    i: usize,
    w: &Walk,
    ctx: &Context,
    ctl: &mut Control,
    rng: &mut impl Rng,
) -> AgentState {
    let (prev, t) = (ctx.prev, ctx.t);
    let me = prev[i];
    if me.pos.distance(ctl.goal) < 1.0 {
        let forward = (ctl.goal - me.pos).x >= 0.0;
        ctl.goal = walk_goal(w, me.pos, rng.random_bool(0.8) == forward, rng);
    }
    if t >= ctl.pause_until && rng.random::<f64>() < SIM_DT / 40.0 {
        ctl.pause_until = t + rng.random_range(2.0..8.0);
    }
    // Ornstein–Uhlenbeck heading noise (τ = 2 s, σ = 0.35 rad/√s).
    let xi: f64 = StandardNormal.sample(rng);
    ctl.heading_noise += -ctl.heading_noise / 2.0 * SIM_DT + 0.35 * SIM_DT.sqrt() * xi;
    let mut desired_speed = if t < ctl.pause_until { 0.0 } else { w.cruise };
    let mut desired_yaw = (ctl.goal - me.pos).to_angle() + ctl.heading_noise;
    // Keep clear of other pedestrians ahead: slow down and sidestep to the right.
    let dir = DVec2::from_angle(me.yaw);
    for &j in ctx.others {
        if j == i {
            continue;
        }
        let rel = prev[j].pos - me.pos;
        let dist = rel.length();
        if dist < 2.0 && rel.dot(dir) > 0.5 * dist {
            desired_speed = desired_speed.min(prev[j].speed * 0.8);
            desired_yaw -= 0.6;
        }
    }
    let turn = (2.0 * wrap(desired_yaw - me.yaw)).clamp(-MAX_WALK_TURN, MAX_WALK_TURN);
    let yaw = wrap(me.yaw + turn * SIM_DT);
    let dv = (desired_speed - me.speed).clamp(-MAX_WALK_ACCEL * SIM_DT, MAX_WALK_ACCEL * SIM_DT);
    let speed = me.speed + dv;
    // Near the band's edges the velocity component towards the edge is capped so that the
    // pedestrian could still stop in time at `MAX_WALK_ACCEL`: no bouncing off the edge.
    let mut v = DVec2::from_angle(yaw) * speed;
    v.x = cap_towards_edge(v.x, me.pos.x, w.x_range);
    v.y = cap_towards_edge(v.y, me.pos.y, w.y_range);
    let pos = me.pos + v * SIM_DT;
    let speed = v.length();
    AgentState {
        pos,
        yaw: if speed > 0.05 { v.to_angle() } else { yaw },
        speed,
        gait: me.gait + speed * SIM_DT / 0.7 * std::f64::consts::PI,
    }
}

/// Limits a velocity component `v` at position `x` inside `range` to √(2·a·d), d being the
/// distance left to the edge it heads for.
fn cap_towards_edge(v: f64, x: f64, range: (f64, f64)) -> f64 {
    let room = if v > 0.0 { range.1 - x } else { x - range.0 };
    let cap = (2.0 * MAX_WALK_ACCEL * room.max(0.0)).sqrt();
    v.clamp(-cap, cap)
}

/// Indices of the agents kept: each agent (with its trailer, if any) is kept only if at no
/// step it overlaps, in bird's-eye view with a 5 cm margin, any agent kept before it.
/// Agent 0 is always kept.
pub fn reject_overlaps(plans: &[AgentPlan], history: &[Vec<AgentState>]) -> Vec<bool> {
    let n = plans.len();
    let unit: Vec<usize> = (0..n)
        .map(|i| match plans[i].motion {
            Motion::Towed { tractor } => tractor,
            _ => i,
        })
        .collect();
    let mut kept = vec![false; n];
    for u in 0..n {
        if unit[u] != u {
            continue;
        }
        let members: Vec<usize> = (u..n).filter(|&i| unit[i] == u).collect();
        let clash = members.iter().any(|&i| {
            (0..n).any(|j| {
                kept[j]
                    && unit[j] != u
                    && overlaps_ever(&plans[i], &history[i], &plans[j], &history[j])
            })
        });
        for i in members {
            kept[i] = !clash || u == 0;
        }
    }
    kept
}

fn overlaps_ever(pa: &AgentPlan, ha: &[AgentState], pb: &AgentPlan, hb: &[AgentState]) -> bool {
    let margin = 0.05;
    let ra = 0.5 * pa.size.x.hypot(pa.size.y) + margin;
    let rb = 0.5 * pb.size.x.hypot(pb.size.y) + margin;
    let ca = Cuboid::new(Vector::new(
        0.5 * pa.size.y + margin,
        0.5 * pa.size.x + margin,
    ));
    let cb = Cuboid::new(Vector::new(
        0.5 * pb.size.y + margin,
        0.5 * pb.size.x + margin,
    ));
    ha.iter().zip(hb).any(|(a, b)| {
        a.pos.distance_squared(b.pos) < (ra + rb) * (ra + rb) && {
            let ia = Isometry::new(Vector::new(a.pos.x, a.pos.y), a.yaw);
            let ib = Isometry::new(Vector::new(b.pos.x, b.pos.y), b.yaw);
            parry2d_f64::query::intersection_test(&ia, &ca, &ib, &cb).unwrap_or(true)
        }
    })
}
