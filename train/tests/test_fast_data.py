"""The trainer's fast data path gives the same samples as the plain one:
`crop_window` (the crop read through `CellCloud`'s ground cells) equals
`crop_in_range` of the whole cloud row for row, and `voxelize` (one integer
key per voxel) equals the coordinate-row `np.unique` it replaced.
Random clouds; the seed is printed (replay with TRAJTRACK_TEST_SEED)."""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "train"))
from trajtrack_ref.data import CellCloud, crop_window  # noqa: E402
from trajtrack_ref.stage1 import crop_in_range, preset, voxelize  # noqa: E402

SEED = int(os.environ.get("TRAJTRACK_TEST_SEED", np.random.SeedSequence().entropy % 2**32))


def cloud(rng, n: int) -> np.ndarray:
    """A sweep-like cloud: points up to 60 m out, some clustered on objects."""
    far = rng.uniform(-60, 60, (n, 2))
    near = rng.normal(0, 3, (n // 3, 2)) + rng.uniform(-20, 20, 2)
    xy = np.concatenate([far, near])
    z = rng.uniform(-2, 3, (len(xy), 1))
    intensity = rng.uniform(0, 1, (len(xy), 1))
    return np.concatenate([xy, z, intensity], axis=1).astype(np.float32)


def reference_voxelize(points, cfg):
    """The coordinate-row implementation `voxelize` replaced."""
    pts = points.astype(np.float32)
    lo = np.array(cfg.point_cloud_range[:3], dtype=np.float32)
    vs = np.array(cfg.voxel_size, dtype=np.float32)
    span = np.array(cfg.point_cloud_range[3:], dtype=np.float32) - lo
    dims = np.round(span / vs).astype(np.int64)
    idx = np.floor((pts[:, :3] - lo) / vs).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < dims), axis=1)
    pts, idx = pts[ok], idx[ok]
    uniq, inverse = np.unique(idx[:, ::-1], axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(uniq), 4), dtype=np.float64)
    np.add.at(sums, inverse, pts.astype(np.float64))
    counts = np.bincount(inverse, minlength=len(uniq)).astype(np.float64)
    return (sums / counts[:, None]).astype(np.float32), uniq.astype(np.int32)


@pytest.mark.parametrize("name", ["lite-car", "lite-pedestrian"])
def test_crop_window_equals_the_whole_cloud_crop(name):
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    window = preset(name).point_cloud_range
    for n in (0, 1, 7, 5000, 40001):
        pts = cloud(rng, n) if n else np.zeros((0, 4), np.float32)
        cells = CellCloud(pts)
        assert np.array_equal(cells.all(), pts)
        for _ in range(40):
            # Centres on the cloud, at its edge and well off it.
            center = np.array([*rng.uniform(-75, 75, 2), rng.uniform(-1, 1)])
            yaw = float(rng.uniform(-np.pi, np.pi))
            fast = crop_window(cells, center, yaw, window)
            plain = crop_in_range(pts, center, yaw, window) if n else np.zeros((1, 4), np.float32)
            assert fast.dtype == plain.dtype
            assert np.array_equal(fast, plain), f"seed {SEED}, n {n}, centre {center}, yaw {yaw}"


def test_voxelize_equals_the_row_unique():
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    for name in ("lite-car", "lite-pedestrian"):
        cfg = preset(name)
        lo, hi = np.array(cfg.point_cloud_range[:3]), np.array(cfg.point_cloud_range[3:])
        for n in (0, 1, 3, 999, 12345):
            xyz = rng.uniform(lo - 0.5, hi + 0.5, (n, 3))
            pts = np.concatenate([xyz, rng.uniform(0, 1, (n, 1))], axis=1).astype(np.float32)
            f, c = voxelize(pts, cfg)
            rf, rc = reference_voxelize(pts, cfg)
            assert np.array_equal(c, rc), f"seed {SEED}, {name}, n {n}"
            assert np.array_equal(f, rf), f"seed {SEED}, {name}, n {n}"
