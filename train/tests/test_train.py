"""A short training run on a tiny simulated split: the loss decreases, the
run resumes from its checkpoint, DDP (gloo, world size 1) runs, and the
export loads back into the reference models with the same outputs.

Needs the release binary (`cargo build --release`) to simulate the data."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "train"))
import train  # noqa: E402
from trajtrack_ref.data import TrainSampler, imm_window, load_nuscenes  # noqa: E402
from trajtrack_ref.imm import IMM, ImmConfig  # noqa: E402
from trajtrack_ref.stage1 import Stage1, Stage1Config, preset  # noqa: E402

BINARY = ROOT / "target/release/trajtrack"


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    if not BINARY.exists():
        pytest.skip("needs target/release/trajtrack (cargo build --release)")
    out = tmp_path_factory.mktemp("sim")
    subprocess.run([str(BINARY), "simulate", "--preset", "nuscenes", "--scenes", "2", "--val-scenes", "1",
                    "--frames", "12", "--seed", "5", "--crop", "12", "--out", str(out)], check=True,
                   capture_output=True)
    return out


def run(sim, tmp_path, *extra):
    args = ["--data", str(sim), "--category", "pedestrian", "--batch-size", "4", "--log-every", "1",
            "--seed", "3", "--checkpoint", str(tmp_path / "ck.pt"), *extra]
    torch.manual_seed(0)
    return train.main(args)


def test_reader_and_sampler(sim):
    tracklets, store = load_nuscenes(sim, "pedestrian", "train")
    assert tracklets and all(len(t.boxes) == len(t.clouds) for t in tracklets)
    cfg = preset("lite-pedestrian")
    sampler = TrainSampler(tracklets, store, cfg.point_cloud_range, seed=1)
    assert len(sampler) == 4 * sum(len(t.boxes) for t in tracklets)
    for i in range(0, len(sampler), max(1, len(sampler) // 20)):
        s = sampler[i]
        assert len(s["this_points"]) > 5  # search_thr
        lo, hi = np.array(cfg.point_cloud_range[:3]), np.array(cfg.point_cloud_range[3:])
        assert np.all((s["prev_points"][:, :3] > lo) & (s["prev_points"][:, :3] < hi)) or not s["prev_points"].any()
        assert s["history"].shape == (4, 2) and s["future"].shape == (12, 2)
    # Candidate 0 is unperturbed and unflipped up to the sign of y: the label
    # is the GT motion prev → this in the prev GT's frame.
    sampler.flip = False
    for a in range(len(sampler) // 4):
        s = sampler.try_sample(4 * a)
        if s is not None:
            break
    tr, this, cand = sampler.locate(4 * a)
    assert cand == 0
    prev = max(this - 1, 0)
    np.testing.assert_allclose(s["box_label"], tr.boxes[prev].to_local(tr.boxes[this].center), atol=1e-5)


def test_reverse_runs_the_pair_backwards(sim):
    # --reverse 1: candidate 0 of frame t ≥ 1 is the pair t → t − 1, its
    # label the GT motion back in frame t's box frame, its crops the other
    # way round; with 0 the released pair t − 1 → t.
    tracklets, store = load_nuscenes(sim, "pedestrian", "train")
    cfg = preset("lite-pedestrian")
    forward = TrainSampler(tracklets, store, cfg.point_cloud_range, flip=False, seed=1)
    backward = TrainSampler(tracklets, store, cfg.point_cloud_range, flip=False, reverse=1.0, seed=1)
    checked = 0
    for a in range(len(forward) // 4):
        tr, this, _ = forward.locate(4 * a)
        if this == 0:
            continue
        f, b = forward.try_sample(4 * a), backward.try_sample(4 * a)
        if f is None or b is None:
            continue
        moved = tr.boxes[this - 1].to_local(tr.boxes[this].center)
        np.testing.assert_allclose(f["box_label"], moved, atol=1e-5)
        np.testing.assert_allclose(b["box_label"], tr.boxes[this].to_local(tr.boxes[this - 1].center), atol=1e-5)
        if np.linalg.norm(moved[:2]) > 0.3:
            assert b["box_label"][:2] @ f["box_label"][:2] < 0  # backwards
            assert not np.array_equal(b["this_points"], f["this_points"])
        checked += 1
    assert checked >= 5


def test_moving_weight_draws_moving_pairs_more_often(sim):
    # draw_weights: W where the GT centre moved > 0.5 m from the previous
    # frame, 1 elsewhere; OnlineBatches then draws the moving indices W times
    # as often per index, on each rank's own shard.
    tracklets, store = load_nuscenes(sim, "pedestrian", "train")
    cfg = preset("lite-pedestrian")
    sampler = TrainSampler(tracklets, store, cfg.point_cloud_range, seed=1)
    weights = sampler.draw_weights(4.0)
    moving = np.zeros(len(sampler), bool)
    for i in range(len(sampler)):
        tr, this, _ = sampler.locate(i)
        step = np.linalg.norm(tr.boxes[this].center[:2] - tr.boxes[max(this - 1, 0)].center[:2])
        moving[i] = step > 0.5
    assert moving.any() and not moving.all()
    np.testing.assert_array_equal(weights, np.where(moving, 4.0, 1.0))
    world, rank = 2, 1
    batches = train.OnlineBatches(sampler, cfg, 4000, world, rank, weights)
    idx = batches.draw()
    assert np.all(idx % world == rank) and idx.max() < len(sampler)
    shard = moving[rank::world][: len(sampler) // world]
    expected = 4.0 * shard.sum() / (4.0 * shard.sum() + (~shard).sum())
    share = moving[idx].mean()
    assert abs(share - expected) < 0.05, (share, expected)
    uniform = train.OnlineBatches(sampler, cfg, 4000, world, rank).draw()
    assert moving[uniform].mean() < share - 0.1


def test_imm_window_matches_the_rust_rule():
    # ImmConfig::window, H = 4, current_future_index = 3 (src/model/imm/config.rs).
    assert imm_window(1, 4, 3) == ([0, 0, 0, 0], 0)
    assert imm_window(3, 4, 3) == ([0, 0, 1, 2], 0)
    assert imm_window(4, 4, 3) == ([0, 1, 2, 3], 0)
    assert imm_window(6, 4, 3) == ([0, 1, 2, 3], 2)
    assert imm_window(20, 4, 3) == ([13, 14, 15, 16], 3)  # newest = t − 1 − 3, future[3] = frame t


def test_loss_decreases_resumes_and_exports(sim, tmp_path):
    export = tmp_path / "w.safetensors"
    state = run(sim, tmp_path, "--max-steps", "30", "--export", str(export))
    hist = [h["total"] for h in state["history"]]
    assert len(hist) == 30
    first, last = np.mean(hist[:10]), np.mean(hist[-10:])
    print(f"total loss: first 10 steps {first:.3f}, last 10 steps {last:.3f}")
    assert last < first

    resumed = run(sim, tmp_path, "--max-steps", "33", "--resume")
    assert resumed["step"] == 33 and len(resumed["history"]) == 33

    # The export: official names, config metadata, loads strictly into the
    # reference models and gives the trained model's outputs.
    with safe_open(str(export), "pt") as f:
        meta = json.loads(f.metadata()["config"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    s1cfg = Stage1Config(**meta["stage1"])
    assert s1cfg == preset("lite-pedestrian")
    stage1 = Stage1(s1cfg)
    stage1.load_state_dict({k: v for k, v in tensors.items() if not k.startswith("imm.")})
    imm = IMM(ImmConfig(**meta["imm"]))
    imm.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("imm.")})
    assert not any(k.startswith("head.criterion") for k in tensors)
    assert any(k.endswith("running_var") for k in tensors)
    ck = torch.load(tmp_path / "ck.pt", weights_only=False)
    model = train.TrajTrackTrain(s1cfg, ImmConfig(**meta["imm"]))
    # The checkpoint has 3 more steps than the export; compare with a fresh export of it instead.
    model.load_state_dict(ck["model"])
    model.eval()
    state_now, _ = train.export_state(model)
    stage1.load_state_dict({k: v for k, v in state_now.items() if not k.startswith("imm.")})
    stage1.eval()
    pts = np.random.default_rng(0).uniform(-1.5, 1.5, (200, 4)).astype(np.float32)
    batch = train.collate([{"prev_points": pts, "this_points": pts[::-1].copy(), "wlh": np.ones(3, np.float32),
                            "box_label": np.zeros(3, np.float32), "history": np.zeros((4, 2), np.float32),
                            "future": np.zeros((12, 2), np.float32), "future_mask": np.ones(12, np.float32),
                            "heading": 0.0}], s1cfg, torch.device("cpu"))
    with torch.no_grad():
        a = stage1.forward_voxels(batch["voxel_features"], batch["voxel_coords"], 2, batch["wlh"])[2]
        b = model.stage1.forward_voxels(batch["voxel_features"], batch["voxel_coords"], 2, batch["wlh"])[2]
    assert torch.equal(a, b)


@pytest.mark.parametrize("extra", [[], ["--imm-batch", "0"]])
def test_ddp_gloo_world_size_one(sim, tmp_path, monkeypatch, extra):
    # With --imm-batch 0 (Stage 1 alone) the IMM gets no gradient, which DDP
    # must be told of or it stops at the second step.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for k, v in {"WORLD_SIZE": "1", "RANK": "0", "LOCAL_RANK": "0", "MASTER_ADDR": "127.0.0.1",
                 "MASTER_PORT": str(port)}.items():
        monkeypatch.setenv(k, v)
    state = run(sim, tmp_path, "--max-steps", "3", *extra)
    assert state["step"] == 3
