"""KITTI-tracking reading (trajtrack_ref/data.py `load_kitti`)."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "train"))
from trajtrack_ref.data import DataError, TrainSampler, kitti_box, load_dataset, load_kitti  # noqa: E402
from trajtrack_ref.stage1 import preset  # noqa: E402

BINARY = ROOT / "target/release/trajtrack"


def test_box_conversion_matches_spec_vector():
    # docs/data-and-metrics.md §8.8 (idealised Tr_velo_cam).
    tr = np.array([[0, -1, 0, 0], [0, 0, -1, -0.08], [1, 0, 0, -0.27]], np.float64)
    box = kitti_box(1.5, 1.6, 4.0, 2.0, 1.7, 15.0, 0.3, tr)
    np.testing.assert_allclose(box.center, [15.27, -2.0, -1.03], atol=1e-12)
    np.testing.assert_allclose(box.wlh, [1.6, 4.0, 1.5])
    assert abs(box.yaw - (-1.8707963267948966)) < 1e-12


def test_simulated_kitti_loads_and_samples(tmp_path):
    if not BINARY.exists():
        pytest.skip("needs target/release/trajtrack (cargo build --release)")
    subprocess.run([str(BINARY), "simulate", "--preset", "kitti", "--scenes", "2", "--val-scenes", "1",
                    "--frames", "6", "--seed", "1", "--out", str(tmp_path)], check=True, capture_output=True)
    tracklets, store = load_dataset(tmp_path, "car", "train")
    assert tracklets and all(t.token.startswith("0000:") for t in tracklets)
    cloud = store.get(tracklets[0].clouds[0])
    assert cloud.shape[1] == 4 and len(cloud) > 100
    # One entry per scan however many tracklets see it (one per tracklet
    # frame held a copy of the scan per car and grew the trainer to 19 GB).
    scans = {c for t in tracklets for c in t.clouds}
    assert len(store.entries) == len(scans) == len({e[0] for e in store.entries})
    assert sum(len(t.clouds) for t in tracklets) > len(scans)
    sampler = TrainSampler(tracklets, store, preset("lite-car").point_cloud_range, seed=0)
    sample = sampler[0]
    assert len(sample["this_points"]) > 5
    # Malformed labels are typed errors with file and line.
    label = tmp_path / "training" / "label_02" / "0000.txt"  # the train sequence
    label.write_text(label.read_text().rstrip("\n") + "\n0 1 Car 0 0\n")
    with pytest.raises(DataError, match=r"label_02/0000.txt:\d+: 5 columns"):
        load_kitti(tmp_path, "car", "train")
