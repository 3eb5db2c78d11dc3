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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_route_is_parameterised_by_arc_length() {
        let r = Route::straight(DVec2::new(0.0, 1.0), DVec2::new(10.0, 1.0));
        assert!((r.length() - 10.0).abs() < 1e-9);
        assert!(r.point(3.25).distance(DVec2::new(3.25, 1.0)) < 1e-9);
        // Past the end the route continues straight.
        assert!(r.point(12.0).distance(DVec2::new(12.0, 1.0)) < 1e-9);
        assert!((r.project(DVec2::new(4.1, 1.3), 0.0) - 4.0).abs() < 1e-9);
    }

    #[test]
    fn fillet_is_a_tangent_circular_arc() {
        // A left turn from +x to +y at (20, 0) with radius 8: the arc's center is (12, 8).
        let r = Route::filleted(
            &[DVec2::ZERO, DVec2::new(20.0, 0.0), DVec2::new(20.0, 20.0)],
            8.0,
        );
        let center = DVec2::new(12.0, 8.0);
        let mut on_arc = 0;
        let mut s = 0.0;
        while s < r.length() {
            let p = r.point(s);
            if p.x > 12.0 + 1e-6 && p.y < 8.0 - 1e-6 {
                // Inside the arc's quadrant every point is 8 m from the center, up to the sag
                // of 0.5 m chords on an 8 m circle (4 mm), twice (arc samples, resampling).
                assert!((p.distance(center) - 8.0).abs() < 1e-2, "{p:?}");
                on_arc += 1;
            }
            s += 0.25;
        }
        assert!(on_arc > 40);
        // Straight legs before and after the arc; total length 12 + 4π + 12, to the spacing.
        let len = r.length();
        assert!(
            (len - (24.0 + 4.0 * std::f64::consts::PI)).abs() < 0.5,
            "length {len}"
        );
        assert!(r.tangent(1.0).distance(DVec2::X) < 1e-9);
        assert!(r.tangent(r.length() - 1.0).distance(DVec2::Y) < 1e-6);
    }
}
