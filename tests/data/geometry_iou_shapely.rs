//! 3D IoU against the reference implementation itself: Open3DSOT's
//! `estimateOverlap` (dim 3, z up) run with Shapely 2.2.0 / GEOS 3.14.1 on
//! 300 seeded random box pairs (a third at global-scale coordinates, some
//! sharing center and size, some identical). The fixture
//! `geometry_iou_shapely.txt` was made by a small numpy + pyquaternion +
//! Shapely script (see the header line for the seed).

use glam::DVec3;
use trajtrack::geometry::{Box3, IouMode, iou_3d};

const FIXTURE: &str = include_str!("geometry_iou_shapely.txt");

#[test]
fn open3dsot_iou_matches_shapely() {
    let mut rows = 0;
    let mut worst: f64 = 0.0;
    for (i, line) in FIXTURE.lines().filter(|l| !l.starts_with('#')).enumerate() {
        let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 15, "row {i}");
        let a = Box3::new(
            DVec3::new(v[0], v[1], v[2]),
            DVec3::new(v[3], v[4], v[5]),
            v[6],
        );
        let b = Box3::new(
            DVec3::new(v[7], v[8], v[9]),
            DVec3::new(v[10], v[11], v[12]),
            v[13],
        );
        let got = iou_3d(&a, &b, IouMode::Open3dSot);
        let diff = (got - v[14]).abs();
        worst = worst.max(diff);
        // Different clippers, same geometry: agreement to 1e-9 (global-scale
        // coordinates lose a few digits in Shapely's area).
        assert!(diff < 1e-9, "row {i}: {got} vs shapely {}", v[14]);
        rows += 1;
    }
    println!("{rows} pairs, worst |Δ| = {worst:e}");
    assert_eq!(rows, 300);
}
