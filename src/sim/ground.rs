//! The ground: a gently sloped plane with smooth sinusoidal bumps.

use glam::{DVec2, DVec3};
use rand::Rng;

/// Number of bumps of a random ground (and the most any ground has).
const BUMPS: usize = 3;

/// One sinusoidal undulation `amplitude · sin(wave · p + phase)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Bump {
    wave: DVec2,
    amplitude: f64,
    phase: f64,
}

/// Height field `z = slope · p + Σ bumps(p)` over the street frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Ground {
    slope: DVec2,
    bumps: Vec<Bump>,
    /// Σ |amplitude|: the field stays within ± this of the plane.
    envelope: f64,
}

impl Ground {
    /// A flat plane z = 0 (used by tests and as a building block).
    pub fn flat() -> Self {
        Self {
            slope: DVec2::ZERO,
            bumps: Vec::new(),
            envelope: 0.0,
        }
    }

    /// A plane with gradient `slope` and no bumps.
    pub fn plane(slope: DVec2) -> Self {
        Self {
            slope,
            bumps: Vec::new(),
            envelope: 0.0,
        }
    }

    /// A random gentle ground: grade up to `max_grade` and three bumps of wavelength
    /// 15–60 m with a total amplitude of at most `max_bump` metres.
    pub fn random(rng: &mut impl Rng, max_grade: f64, max_bump: f64) -> Self {
        let slope = DVec2::new(
            rng.random_range(-max_grade..=max_grade),
            rng.random_range(-max_grade..=max_grade) * 0.5,
        );
        let bumps: Vec<Bump> = (0..BUMPS)
            .map(|_| {
                let wavelength = rng.random_range(15.0..60.0);
                let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                Bump {
                    wave: DVec2::new(angle.cos(), angle.sin())
                        * (std::f64::consts::TAU / wavelength),
                    amplitude: rng.random_range(0.0..max_bump / 3.0),
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                }
            })
            .collect();
        let envelope = bumps.iter().map(|b| b.amplitude.abs()).sum();
        Self {
            slope,
            bumps,
            envelope,
        }
    }

    /// Ground height at horizontal position `p`.
    pub fn height(&self, p: DVec2) -> f64 {
        self.slope.dot(p)
            + self
                .bumps
                .iter()
                .map(|b| b.amplitude * (b.wave.dot(p) + b.phase).sin())
                .sum::<f64>()
    }

    /// Upward unit normal at horizontal position `p`.
    pub fn normal(&self, p: DVec2) -> DVec3 {
        let grad = self.slope
            + self
                .bumps
                .iter()
                .map(|b| b.wave * (b.amplitude * (b.wave.dot(p) + b.phase).cos()))
                .sum::<DVec2>();
        DVec3::new(-grad.x, -grad.y, 1.0).normalize()
    }

    /// First intersection parameter of the ray `origin + t·dir` with the ground in
    /// `(0, t_max]`, if any. The origin must be above the ground.
    ///
    /// Along the ray the clearance is f(t) = g₀ + g₁t − Σ Aᵢ sin(aᵢ + bᵢt). The field lies
    /// within ±`envelope` of the plane, so the first crossing lies between the ray's crossings
    /// of the two offset planes; it is bracketed by a march in 2 m steps and refined by
    /// Newton steps kept inside the bracket (bisection where Newton would leave it), to 0.1 mm.
    pub fn intersect(&self, origin: DVec3, dir: DVec3, t_max: f64) -> Option<f64> {
        let g0 = origin.z - self.slope.dot(DVec2::new(origin.x, origin.y));
        let g1 = dir.z - self.slope.dot(DVec2::new(dir.x, dir.y));
        if g1 >= 0.0 {
            return None;
        }
        let t_lo = ((self.envelope - g0) / g1).max(0.0);
        let t_hi = (-self.envelope - g0) / g1;
        if t_lo > t_max {
            return None;
        }
        if self.envelope == 0.0 {
            return (t_hi <= t_max).then_some(t_hi);
        }
        let (o, d) = (DVec2::new(origin.x, origin.y), DVec2::new(dir.x, dir.y));
        let mut waves = [(0.0, 0.0, 0.0); BUMPS];
        for (w, b) in waves.iter_mut().zip(&self.bumps) {
            *w = (b.amplitude, b.wave.dot(o) + b.phase, b.wave.dot(d));
        }
        let waves = &waves[..self.bumps.len()];
        // Clearance and its derivative along the ray.
        let f = |t: f64| {
            let mut value = g0 + g1 * t;
            let mut slope = g1;
            for &(amp, a, b) in waves {
                let (s, c) = (a + b * t).sin_cos();
                value -= amp * s;
                slope -= amp * b * c;
            }
            (value, slope)
        };
        let t_end = t_hi.min(t_max);
        let steps = (((t_end - t_lo) / 2.0).ceil() as usize).clamp(1, 32);
        let mut a = t_lo;
        for i in 1..=steps {
            let b = t_lo + (t_end - t_lo) * i as f64 / steps as f64;
            let (fb, _) = f(b);
            if fb <= 0.0 {
                return Some(refine(&f, a, b));
            }
            a = b;
        }
        None
    }
}

/// Safeguarded Newton on a bracket [a, b] with f(a) > 0 ≥ f(b); stops at 0.1 mm.
fn refine(f: &impl Fn(f64) -> (f64, f64), mut a: f64, mut b: f64) -> f64 {
    let mut t = 0.5 * (a + b);
    for _ in 0..40 {
        let (value, slope) = f(t);
        if value > 0.0 {
            a = t;
        } else {
            b = t;
        }
        let newton = t - value / slope;
        let next = if slope < 0.0 && newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        if (next - t).abs() < 1e-4 || b - a < 1e-4 {
            return next;
        }
        t = next;
    }
    t
}
