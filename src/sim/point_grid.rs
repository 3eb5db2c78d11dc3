//! Points of one sweep bucketed on a bird's-eye grid, so that counting the points of many
//! boxes only looks at the points near each box.

use crate::geometry::{Box3, PointCloud, count_points_in_box};

/// A square grid of `cells × cells` buckets of side `cell` metres centred on the origin;
/// points outside fall into the border buckets.
pub struct PointGrid {
    cell: f64,
    cells: usize,
    /// `starts[k]..starts[k + 1]` indexes `order` for bucket k.
    starts: Vec<u32>,
    order: Vec<u32>,
}

impl PointGrid {
    /// Buckets `points` on a grid covering ±`extent` metres with `cell`-metre buckets.
    pub fn new(points: &PointCloud, extent: f64, cell: f64) -> Self {
        let cells = ((2.0 * extent / cell).ceil() as usize).max(1);
        let mut grid = Self {
            cell,
            cells,
            starts: vec![0; cells * cells + 1],
            order: Vec::new(),
        };
        let keys: Vec<usize> = points
            .points()
            .iter()
            .map(|p| grid.key(p[0] as f64, p[1] as f64))
            .collect();
        for &k in &keys {
            grid.starts[k + 1] += 1;
        }
        for k in 0..cells * cells {
            grid.starts[k + 1] += grid.starts[k];
        }
        let mut fill = grid.starts.clone();
        grid.order = vec![0; keys.len()];
        for (i, &k) in keys.iter().enumerate() {
            grid.order[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        grid
    }

    fn index(&self, v: f64) -> usize {
        let half = 0.5 * self.cells as f64 * self.cell;
        (((v + half) / self.cell).floor().max(0.0) as usize).min(self.cells - 1)
    }

    fn key(&self, x: f64, y: f64) -> usize {
        self.index(y) * self.cells + self.index(x)
    }

    /// Number of `points` inside `b` (the inclusive test of
    /// [`count_points_in_box`]), looking only at the buckets under the box.
    pub fn count_in_box(&self, points: &PointCloud, b: &Box3) -> usize {
        let r = 0.5 * b.size.x.hypot(b.size.y);
        let (x0, x1) = (self.index(b.center.x - r), self.index(b.center.x + r));
        let (y0, y1) = (self.index(b.center.y - r), self.index(b.center.y + r));
        let all = points.points();
        let mut near = Vec::new();
        for y in y0..=y1 {
            let row = y * self.cells;
            let (lo, hi) = (
                self.starts[row + x0] as usize,
                self.starts[row + x1 + 1] as usize,
            );
            near.extend(self.order[lo..hi].iter().map(|&i| all[i as usize]));
        }
        count_points_in_box(b, &PointCloud::from_points(near), 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn counts_match_the_full_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<[f32; 4]> = (0..20_000)
            .map(|_| {
                // Some points outside the grid's extent land in border buckets.
                let p: [f32; 3] = [
                    rng.random_range(-70.0..70.0),
                    rng.random_range(-70.0..70.0),
                    rng.random_range(-2.0..3.0),
                ];
                [p[0], p[1], p[2], 0.0]
            })
            .collect();
        let cloud = PointCloud::from_points(pts);
        let grid = PointGrid::new(&cloud, 60.0, 2.0);
        for k in 0..200 {
            let c = DVec3::new(
                rng.random_range(-65.0..65.0),
                rng.random_range(-65.0..65.0),
                0.5,
            );
            let size = DVec3::new(rng.random_range(0.5..3.0), rng.random_range(0.5..12.0), 2.0);
            let b = Box3::new(c, size, rng.random_range(-3.2..3.2));
            assert_eq!(
                grid.count_in_box(&cloud, &b),
                count_points_in_box(&b, &cloud, 1.0),
                "box {k}: {b:?}"
            );
        }
    }
}
