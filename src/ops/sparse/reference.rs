//! CPU references of the active sets and neighbour tables, written from the
//! spconv definitions (docs/stage1.md §4.1) rather than from the shaders' shortcuts.

use super::{NONE, SparseGrid, TAPS};
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// A sparse tensor on the CPU: features (f64) per site key, sorted by key.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseRef {
    /// Its grid.
    pub grid: SparseGrid,
    /// Feature channels per site.
    pub channels: usize,
    /// Site key → features `[channels]`.
    pub sites: BTreeMap<u32, Vec<f64>>,
}

/// The sorted, deduplicated site list of `keys` (what [`super::ActiveSet::finish`] emits).
pub fn active_set_ref(keys: impl IntoIterator<Item = u32>) -> Vec<u32> {
    keys.into_iter()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect()
}

/// Offset k = (a·3 + b)·3 + c as (dz, dy, dx) ∈ {0,1,2}³.
fn offset(k: usize) -> [usize; 3] {
    [k / 9, (k / 3) % 3, k % 3]
}

/// Output sites of a k3 s2 p1 `SparseConv3d` over the input sites `keys`
/// on `grid`: o is active iff some active input i = 2o − 1 + k, k ∈ {0,1,2}³,
/// with 0 ≤ o < out. Sorted keys on `grid.strided()`.
pub fn strided_set_ref(grid: &SparseGrid, keys: &[u32]) -> Vec<u32> {
    let out = grid.strided();
    let dims = [out.d, out.h, out.w];
    let mut set = BTreeSet::new();
    for &key in keys {
        let [b, z, y, x] = grid.coords(key);
        let i = [z, y, x];
        for k in 0..TAPS {
            let off = offset(k);
            // o = (i + 1 − k) / 2 must be a whole number in [0, out).
            let o: Option<Vec<usize>> = (0..3)
                .map(|a| {
                    let t = i[a] as isize + 1 - off[a] as isize;
                    (t >= 0 && t % 2 == 0 && ((t / 2) as usize) < dims[a])
                        .then_some((t / 2) as usize)
                })
                .collect();
            if let Some(o) = o {
                set.insert(out.key(b, o[0], o[1], o[2]));
            }
        }
    }
    set.into_iter().collect()
}

/// Neighbour table with input site `s·o + k − 1` per axis: one row of 27
/// input indices (or [`NONE`]) per output site, rows in `out_keys` order.
fn table_ref(
    in_grid: &SparseGrid,
    in_keys: &[u32],
    out_grid: &SparseGrid,
    out_keys: &[u32],
    stride: usize,
) -> Vec<[u32; TAPS]> {
    let index: HashMap<u32, u32> = in_keys
        .iter()
        .enumerate()
        .map(|(i, &k)| (k, i as u32))
        .collect();
    let dims = [in_grid.d, in_grid.h, in_grid.w];
    out_keys
        .iter()
        .map(|&key| {
            let [b, z, y, x] = out_grid.coords(key);
            let o = [z, y, x];
            std::array::from_fn(|k| {
                let off = offset(k);
                let mut i = [0usize; 3];
                for a in 0..3 {
                    let t = (o[a] * stride + off[a]) as isize - 1;
                    if t < 0 || t as usize >= dims[a] {
                        return NONE;
                    }
                    i[a] = t as usize;
                }
                *index
                    .get(&in_grid.key(b, i[0], i[1], i[2]))
                    .unwrap_or(&NONE)
            })
        })
        .collect()
}

/// Submanifold table of the sorted site list `keys`: row o, entry k is the
/// index of the site at o + offset(k) − 1, or [`NONE`].
pub fn subm_table_ref(grid: &SparseGrid, keys: &[u32]) -> Vec<[u32; TAPS]> {
    table_ref(grid, keys, grid, keys, 1)
}

/// Strided (k3 s2 p1) table: row per site of `out_keys` on `grid.strided()`,
/// entry k is the index in `in_keys` of the site at 2o + offset(k) − 1.
pub fn strided_table_ref(grid: &SparseGrid, in_keys: &[u32], out_keys: &[u32]) -> Vec<[u32; TAPS]> {
    table_ref(grid, in_keys, &grid.strided(), out_keys, 2)
}
