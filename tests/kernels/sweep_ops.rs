//! The sweep gather (`ops::sweep`) against its CPU reference:
//! random sweeps (seed printed; replay with TRAJTRACK_SEED), the cloud
//! poisoned with NaN first, odd sizes, several items over one source and
//! sources of one block, many blocks and more than one scan chunk (over 256
//! blocks), an empty source and a disc with no point. Rows are copies, so
//! they must match exactly; the packing (item after item, at least one row
//! each) and the items' rows exactly too; two runs bit for bit.

use crate::common::{gpu, poison, rng};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use trajtrack::gpu::{Program, ProgramBuilder, TensorId};
use trajtrack::ops::sweep::{
    Source, SweepShape, SweepTensors, args, sweep_gather, sweep_gather_ref,
};
use trajtrack::ops::voxelize::CropItem;

const RADIUS: f64 = 2.75;

/// `n` points in a square of half-side `half` around (cx, cy), none within
/// 1e-3 m of the disc of radius [`RADIUS`] around (dx, dy).
fn points(
    r: &mut ChaCha8Rng,
    n: usize,
    (cx, cy): (f32, f32),
    half: f32,
    (dx, dy): (f64, f64),
) -> Vec<[f32; 4]> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let p = [
            cx + r.random_range(-half..half),
            cy + r.random_range(-half..half),
            r.random_range(-2.0f32..3.0),
            r.random_range(0.0f32..255.0),
        ];
        let d = (f64::from(p[0]) - dx).hypot(f64::from(p[1]) - dy);
        if (d - RADIUS).abs() > 1e-3 {
            out.push(p);
        }
    }
    out
}

fn item(center: [f64; 3]) -> CropItem {
    let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    CropItem::new(center, id, 0, 0)
}

struct Run {
    p: Program<'static>,
    t: SweepTensors,
    cloud: TensorId,
    items: TensorId,
}

fn build(s: &SweepShape) -> Run {
    let mut b = ProgramBuilder::new(gpu());
    let cloud = b.tensor("cloud", s.cloud_points * 4);
    let items = b.tensor("items", s.items * CropItem::WORDS);
    let t = sweep_gather(&mut b, s, cloud, items).unwrap();
    for x in [cloud, items, t.flag] {
        b.read_back(x);
    }
    Run {
        p: b.build().unwrap(),
        t,
        cloud,
        items,
    }
}

fn run(r: &mut Run, sweeps: &[[f32; 4]], sources: &[Source], items: &[CropItem], s: &SweepShape) {
    let longest = sources.iter().map(|x| x.count as usize).max().unwrap_or(0);
    r.p.write(r.t.sweeps, sweeps).unwrap();
    r.p.write(r.t.sources, sources).unwrap();
    r.p.write(r.t.args, &args(longest, items.len())).unwrap();
    r.p.write(r.items, items).unwrap();
    r.p.write(r.cloud, &poison(s.cloud_points * 4)).unwrap();
    r.p.write(r.t.flag, &[7u32, 7]).unwrap();
    r.p.run().unwrap();
}

#[test]
fn sweep_gather_matches_reference() {
    let mut r = rng("sweep gather");
    let centers = [[812.25, -1603.5, 1.25], [-40.0, 7.5, -0.5], [3.0, 4.0, 0.0]];
    // Source 0: a shared sweep around two targets (3,001 rows, 12 blocks);
    // source 1: 70,001 rows (274 blocks: two scan chunks); source 2: 17
    // rows; source 3: empty.
    let mut sweeps = points(&mut r, 1_500, (812.0, -1603.0), 4.0, (812.25, -1603.5));
    sweeps.extend(points(&mut r, 1_501, (-40.0, 7.0), 3.5, (-40.0, 7.5)));
    let s1 = sweeps.len() as u32;
    sweeps.extend(points(&mut r, 70_001, (3.0, 4.0), 60.0, (3.0, 4.0)));
    let s2 = sweeps.len() as u32;
    sweeps.extend(points(&mut r, 17, (3.0, 4.0), 3.0, (3.0, 4.0)));
    let sources = [
        Source {
            first: 0,
            count: s1,
        },
        Source {
            first: 0,
            count: s1,
        },
        Source {
            first: s1,
            count: s2 - s1,
        },
        Source {
            first: 0,
            count: s1,
        },
        Source {
            first: s2,
            count: 17,
        },
        Source {
            first: s2,
            count: 0,
        },
        Source {
            first: s1,
            count: s2 - s1,
        },
    ];
    let items = [
        item(centers[0]),
        item(centers[1]),
        item(centers[2]),
        item([900.0, 0.0, 0.0]),
        item(centers[2]),
        item(centers[2]),
        item([40.0, -20.0, 0.5]),
    ];
    let reference = sweep_gather_ref(&sweeps, &sources, &items, RADIUS);
    let needed: usize = reference.iter().map(Vec::len).sum();
    let s = SweepShape {
        items: items.len(),
        sweep_rows: sweeps.len() + 5,
        cloud_points: needed + 9,
        radius: RADIUS,
    };
    let mut g = build(&s);
    run(&mut g, &sweeps, &sources, &items, &s);
    assert_eq!(
        g.p.read::<u32>(g.t.flag),
        &[0, needed as u32],
        "flag, rows needed"
    );
    let cloud: Vec<[f32; 4]> = g.p.read::<[f32; 4]>(g.cloud).to_vec();
    let got_items: Vec<CropItem> = g.p.read::<CropItem>(g.items).to_vec();
    let mut first = 0;
    for (b, (want, it)) in reference.iter().zip(&got_items).enumerate() {
        assert_eq!(
            (it.first, it.count),
            (first, want.len() as u32),
            "item {b}: rows"
        );
        assert_eq!(it.center, items[b].center, "item {b}: centre untouched");
        let rows = &cloud[first as usize..first as usize + want.len()];
        let same = rows
            .iter()
            .zip(want)
            .all(|(a, w)| a.map(f32::to_bits) == w.map(f32::to_bits));
        assert!(same, "item {b}: rows differ from the reference");
        first += want.len() as u32;
    }
    assert!(
        reference[0].len() > 50 && reference[2].len() > 50,
        "discs are not trivial"
    );
    assert_eq!(
        reference[3].len(),
        1,
        "a far disc keeps only the empty-crop row"
    );
    assert_eq!(
        reference[5].len(),
        1,
        "an empty source gets the empty-crop row"
    );
    assert!(
        cloud[needed..].iter().all(|q| q.iter().all(|v| v.is_nan())),
        "rows past the items untouched"
    );
    let again: Vec<[f32; 4]> = {
        run(&mut g, &sweeps, &sources, &items, &s);
        g.p.read::<[f32; 4]>(g.cloud).to_vec()
    };
    let bitwise = cloud[..needed]
        .iter()
        .zip(&again)
        .all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits));
    assert!(bitwise, "a second run differs");
}

#[test]
fn sweep_gather_past_the_cloud_sets_the_overflow_flag() {
    let mut r = rng("sweep gather overflow");
    let sweeps = points(&mut r, 999, (0.0, 0.0), 2.0, (0.0, 0.0));
    let sources = [Source {
        first: 0,
        count: 999,
    }; 3];
    let items = [
        item([0.0, 0.0, 0.0]),
        item([0.5, 0.0, 0.0]),
        item([50.0, 0.0, 0.0]),
    ];
    let needed: usize = sweep_gather_ref(&sweeps, &sources, &items, RADIUS)
        .iter()
        .map(Vec::len)
        .sum();
    let s = SweepShape {
        items: 3,
        sweep_rows: 999,
        cloud_points: needed - 1,
        radius: RADIUS,
    };
    let mut g = build(&s);
    run(&mut g, &sweeps, &sources, &items, &s);
    assert_eq!(g.p.read::<u32>(g.t.flag), &[1, needed as u32]);
    let cloud = g.p.read::<f32>(g.cloud);
    assert!(
        cloud.iter().all(|v| v.is_nan()),
        "nothing is packed on overflow"
    );
}
