//! Routes: densely sampled centre lines that vehicles follow.

use glam::DVec2;

/// A polyline resampled at a fixed spacing, with cumulative arc length.
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    points: Vec<DVec2>,
    spacing: f64,
}

/// Sample spacing of routes, metres.
const SPACING: f64 = 0.5;

impl Route {
    /// A straight route from `a` to `b`.
    pub fn straight(a: DVec2, b: DVec2) -> Self {
        Self::through(&[a, b])
    }

    /// A route through `corners`, with each inner corner rounded by a circular arc of
    /// radius `radius` (tangent to both legs); legs must be long enough for the arcs.
    pub fn filleted(corners: &[DVec2], radius: f64) -> Self {
        let mut pts = vec![corners[0]];
        for w in corners.windows(3) {
            let (a, c, b) = (w[0], w[1], w[2]);
            let u = (c - a).normalize();
            let v = (b - c).normalize();
            let turn = u.perp_dot(v).atan2(u.dot(v));
            let cut = radius * (0.5 * turn.abs()).tan();
            let start = c - u * cut;
            let left = if turn > 0.0 { u.perp() } else { -u.perp() };
            let center = start + left * radius;
            let n = ((turn.abs() * radius / SPACING).ceil() as usize).max(2);
            let a0 = (start - center).to_angle();
            for k in 0..=n {
                let ang = a0 + turn * k as f64 / n as f64;
                pts.push(center + DVec2::from_angle(ang) * radius);
            }
        }
        pts.push(corners[corners.len() - 1]);
        Self::through(&pts)
    }

    /// Resamples the polyline through `pts` every [`SPACING`] metres.
    fn through(pts: &[DVec2]) -> Self {
        let mut out = vec![pts[0]];
        let mut carry = 0.0;
        for w in pts.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = a.distance(b);
            let mut s = SPACING - carry;
            while s <= len {
                out.push(a + (b - a) * (s / len));
                s += SPACING;
            }
            carry = len - (s - SPACING);
        }
        if out
            .last()
            .is_some_and(|p| p.distance(pts[pts.len() - 1]) > 1e-9)
        {
            out.push(pts[pts.len() - 1]);
        }
        Self {
            points: out,
            spacing: SPACING,
        }
    }

    /// Total length, metres (approximately, to the sample spacing).
    pub fn length(&self) -> f64 {
        self.spacing * (self.points.len() - 1) as f64
    }

    /// Point at arc length `s`, clamped to the route; extended straight past the end.
    pub fn point(&self, s: f64) -> DVec2 {
        let last = self.points.len() - 1;
        let f = s / self.spacing;
        if f >= last as f64 {
            return self.points[last] + self.tangent(s) * (s - self.length());
        }
        let i = f.max(0.0).floor() as usize;
        let frac = f.max(0.0) - i as f64;
        self.points[i].lerp(self.points[i + 1], frac)
    }

    /// Unit tangent at arc length `s`.
    pub fn tangent(&self, s: f64) -> DVec2 {
        let last = self.points.len() - 1;
        let i = ((s / self.spacing).max(0.0).floor() as usize).min(last - 1);
        (self.points[i + 1] - self.points[i]).normalize()
    }

    /// Arc length of the route point nearest to `p`, searched forward from `hint`.
    pub fn project(&self, p: DVec2, hint: f64) -> f64 {
        let last = self.points.len() - 1;
        let start = ((hint / self.spacing).max(0.0) as usize).min(last);
        let end = (start + 40).min(last);
        let mut best = (f64::INFINITY, start);
        for i in start.saturating_sub(4)..=end {
            let d = self.points[i].distance_squared(p);
            if d < best.0 {
                best = (d, i);
            }
        }
        if best.1 == last {
            // Past the end: extrapolate along the final tangent.
            return self.length()
                + (p - self.points[last])
                    .dot(self.tangent(self.length()))
                    .max(0.0);
        }
        best.1 as f64 * self.spacing
    }
}
