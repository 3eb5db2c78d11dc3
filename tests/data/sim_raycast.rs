//! Ray-caster checks against analytic cases: a wall at a known distance, the visible faces
//! of a box, occlusion of one box by another, cylinders, spheres and the ground field.

use glam::{DVec2, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use trajtrack::geometry::{Box3, PointCloud, count_points_in_box};
use trajtrack::sim::{
    Ground, Material, Prepared, Primitive, ScanNoise, Scanner, SensorPose, SensorSpec, Shape,
};

const SENSOR_HEIGHT: f64 = 1.8;

fn scan(shapes: &[Shape], ground: &Ground, noise: ScanNoise, yaw: f64) -> Vec<[f32; 4]> {
    let prims: Vec<Prepared> = shapes
        .iter()
        .map(|s| Prepared::new(Primitive::fixed(*s, Material::Concrete)))
        .collect();
    let mut scanner = Scanner::new(SensorSpec::nuscenes());
    let pose = SensorPose {
        origin: DVec3::new(0.0, 0.0, SENSOR_HEIGHT),
        yaw,
    };
    scanner
        .scan(
            pose,
            ground,
            &prims,
            noise,
            &mut ChaCha8Rng::seed_from_u64(7),
        )
        .into_points()
}

/// A wall whose face is at x = 10 m, 1 m thick, spanning y ∈ [−50, 50], z ∈ [−5, 20].
fn wall_at_10m() -> Shape {
    Shape::Cuboid(Box3::new(
        DVec3::new(10.5, 0.0, 7.5),
        DVec3::new(100.0, 1.0, 25.0),
        0.0,
    ))
}

fn xyz(p: &[f32; 4]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

fn count(b: &Box3, points: &[[f32; 4]]) -> usize {
    count_points_in_box(b, &PointCloud::from_points(points.to_vec()), 1.0)
}

#[test]
fn wall_at_known_distance() {
    let wall = wall_at_10m();
    let pts = scan(&[wall], &Ground::flat(), ScanNoise::EXACT, 0.0);
    // Every point is on the wall face (x = 10) or on the ground (z = −1.8 in the sensor
    // frame) in front of it.
    let mut on_wall = 0;
    for p in pts.iter().map(xyz) {
        if (p.x - 10.0).abs() < 1e-4 {
            on_wall += 1;
        } else {
            assert!(
                (p.z + SENSOR_HEIGHT).abs() < 1e-4 && p.x < 10.0,
                "point off wall and ground: {p:?}"
            );
        }
    }
    assert!(on_wall > 3000, "only {on_wall} wall points");
}

#[test]
fn wall_range_noise_has_the_requested_spread() {
    let wall = wall_at_10m();
    let noise = ScanNoise {
        dropout: 0.0,
        range_sigma: 0.02,
    };
    let pts = scan(&[wall], &Ground::flat(), noise, 0.0);
    // Range error along the ray: r·(x/|p|) is the noisy range projected on x, so
    // (|p| − 10/cosθ) is the range error, with θ the angle to the wall normal.
    let errs: Vec<f64> = pts
        .iter()
        .map(xyz)
        .filter(|p| p.x > 5.0 && p.z > -1.7)
        .map(|p| p.length() - 10.0 * p.length() / p.x)
        .collect();
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let sd = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    // The error is a noise of σ = 2 cm; 3000+ samples put the estimate within ±10 %.
    assert!(mean.abs() < 0.002, "mean range error {mean}");
    assert!((sd - 0.02).abs() < 0.002, "range noise sd {sd}");
}

#[test]
fn box_shows_only_its_visible_faces() {
    let b = Box3::new(
        DVec3::new(6.0, 4.0, 0.75 + 0.01),
        DVec3::new(2.0, 4.0, 1.5),
        0.4,
    );
    let pts = scan(&[Shape::Cuboid(b)], &Ground::flat(), ScanNoise::EXACT, 0.0);
    let sensor = DVec3::new(0.0, 0.0, SENSOR_HEIGHT);
    let half = DVec3::new(2.0, 1.0, 0.75);
    let mut faces_seen = [0usize; 6];
    for p in pts.iter().map(|p| xyz(p) + sensor) {
        let l = b.to_local(p);
        if l.x.abs() > half.x + 1e-3 || l.y.abs() > half.y + 1e-3 || l.z.abs() > half.z + 1e-3 {
            continue;
        }
        // The face the point lies on, and its outward normal in the box frame.
        let k = (0..3)
            .find(|&k| (l[k].abs() - half[k]).abs() < 1e-3)
            .expect("point on a face");
        let mut n = DVec3::ZERO;
        n[k] = l[k].signum();
        let to_sensor = b.to_local(sensor) - l;
        assert!(
            n.dot(to_sensor) > 0.0,
            "point {l:?} on a face turned away from the sensor"
        );
        faces_seen[2 * k + (l[k] > 0.0) as usize] += 1;
    }
    // From (0, 0, 1.8) the box shows its −x face, one y face and its top.
    let visible = faces_seen.iter().filter(|&&c| c > 0).count();
    assert_eq!(visible, 3, "faces hit: {faces_seen:?}");
    assert!(
        faces_seen[4] == 0,
        "the bottom face was hit: {faces_seen:?}"
    );
}

#[test]
fn a_near_box_occludes_a_far_one() {
    let near = Box3::new(DVec3::new(10.0, 0.0, 1.0), DVec3::new(3.0, 2.0, 4.0), 0.0);
    // Smaller in angle than `near` and entirely inside its shadow.
    let far = Box3::new(DVec3::new(20.0, 0.0, 1.0), DVec3::new(2.0, 2.0, 2.0), 0.0);
    let ground = Ground::flat();
    let to_sensor = |b: &Box3| {
        Box3::new(
            b.center - DVec3::new(0.0, 0.0, SENSOR_HEIGHT),
            b.size,
            b.yaw,
        )
    };
    let both = scan(
        &[Shape::Cuboid(near), Shape::Cuboid(far)],
        &ground,
        ScanNoise::EXACT,
        0.0,
    );
    let alone = scan(&[Shape::Cuboid(far)], &ground, ScanNoise::EXACT, 0.0);
    assert!(count(&to_sensor(&near), &both) > 50);
    assert_eq!(count(&to_sensor(&far), &both), 0);
    assert!(count(&to_sensor(&far), &alone) > 20);
}

#[test]
fn sensor_yaw_rotates_the_points() {
    // With the sensor turned by +90°, a wall ahead along world +x appears along sensor −y.
    let wall = wall_at_10m();
    let pts = scan(
        &[wall],
        &Ground::flat(),
        ScanNoise::EXACT,
        std::f64::consts::FRAC_PI_2,
    );
    let on_wall: Vec<DVec3> = pts
        .iter()
        .map(xyz)
        .filter(|p| p.y < -5.0 && p.z > -1.7)
        .collect();
    assert!(on_wall.len() > 3000);
    assert!(on_wall.iter().all(|p| (p.y + 10.0).abs() < 1e-4));
}

#[test]
fn cylinder_and_sphere_points_lie_on_their_surfaces() {
    let pole = Shape::Cylinder {
        base: DVec3::new(6.0, 0.0, 0.0),
        radius: 0.3,
        height: 5.0,
    };
    let ball = Shape::Sphere {
        center: DVec3::new(0.0, 8.0, 1.0),
        radius: 1.0,
    };
    let pts = scan(&[pole, ball], &Ground::flat(), ScanNoise::EXACT, 0.0);
    let sensor = DVec3::new(0.0, 0.0, SENSOR_HEIGHT);
    let (mut on_pole, mut on_ball) = (0, 0);
    for p in pts.iter().map(|p| xyz(p) + sensor) {
        let rp = (p.x - 6.0).hypot(p.y);
        if rp < 0.5 && p.z > 0.01 {
            assert!(
                (rp - 0.3).abs() < 1e-4 || (p.z - 5.0).abs() < 1e-4,
                "pole point {p:?}"
            );
            on_pole += 1;
        }
        let rb = (p - DVec3::new(0.0, 8.0, 1.0)).length();
        if rb < 1.5 && p.z > 0.01 {
            assert!((rb - 1.0).abs() < 1e-4, "sphere point {p:?}");
            on_ball += 1;
        }
    }
    assert!(
        on_pole > 10 && on_ball > 20,
        "pole {on_pole}, sphere {on_ball}"
    );
}

#[test]
fn bumpy_ground_points_lie_on_the_height_field() {
    let seed = std::env::var("SIM_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(11u64);
    println!("SIM_TEST_SEED={seed}");
    let ground = Ground::random(&mut ChaCha8Rng::seed_from_u64(seed), 0.03, 0.3);
    let origin = DVec3::new(0.0, 0.0, ground.height(DVec2::ZERO) + SENSOR_HEIGHT);
    let mut scanner = Scanner::new(SensorSpec::nuscenes());
    let pose = SensorPose { origin, yaw: 0.0 };
    let pts = scanner
        .scan(
            pose,
            &ground,
            &[],
            ScanNoise::EXACT,
            &mut ChaCha8Rng::seed_from_u64(1),
        )
        .into_points();
    assert!(pts.len() > 15_000, "{} ground points", pts.len());
    for p in pts.iter().map(|p| xyz(p) + origin) {
        let dz = p.z - ground.height(DVec2::new(p.x, p.y));
        // Bisection stops at 0.1 mm along the ray; f32 storage adds ~4 µm at 55 m.
        assert!(dz.abs() < 2e-3, "point {p:?} is {dz} m off the ground");
    }
}

#[test]
fn intensity_follows_reflectance_and_incidence() {
    // Concrete (reflectance 0.25) scaled to nuScenes' 0–255: I ≈ 255 · 0.25 · cos θ.
    let wall = wall_at_10m();
    let pts = scan(&[wall], &Ground::flat(), ScanNoise::EXACT, 0.0);
    let mut checked = 0;
    for p in pts.iter().filter(|p| (p[0] - 10.0).abs() < 1e-3) {
        let v = xyz(p);
        let cos = v.x / v.length();
        let expected = 255.0 * 0.25 * cos;
        // 5 % intensity jitter (σ) and rounding to integers: allow 5σ + 1.
        assert!(
            (p[3] as f64 - expected).abs() <= 0.25 * expected + 1.0,
            "I = {} at cos θ = {cos}",
            p[3]
        );
        checked += 1;
    }
    assert!(checked > 3000);
}
