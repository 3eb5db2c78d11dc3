"""train_imm.py on simulated trajectories: the windows follow the tracker's
history rule, the IMM is written into a Stage 1 file without touching its
Stage 1 tensors and loads back with its alignment, training resumes, and the
evaluation reports constant velocity beside the model.

Needs the release binary (`cargo build --release`) to simulate the data."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "train"))
import train  # noqa: E402
import train_imm  # noqa: E402
from trajtrack_ref.data import trajectory_window  # noqa: E402
from trajtrack_ref.stage1 import preset  # noqa: E402

BINARY = ROOT / "target/release/trajtrack"


def simulate_trajectories(tmp_path_factory, scenes: int, frames: int) -> Path:
    """nuScenes-preset trajectories of seed 7 (JSON lines)."""
    if not BINARY.exists():
        pytest.skip("needs target/release/trajtrack (cargo build --release)")
    out = tmp_path_factory.mktemp("traj") / "t.jsonl"
    subprocess.run([str(BINARY), "simulate", "--preset", "nuscenes", "--scenes", str(scenes), "--frames",
                    str(frames), "--seed", "7", "--trajectories-only", "--out", str(out)],
                   check=True, capture_output=True)
    return out


@pytest.fixture(scope="module")
def trajectories(tmp_path_factory):
    return simulate_trajectories(tmp_path_factory, 3, 20)


def test_windows_follow_the_tracker_rule(trajectories):
    tr = train_imm.read_trajectories([trajectories], "car")
    assert tr and all(len(t) >= 2 for t in tr)
    cfg = train_imm.imm_config(0)
    w = train_imm.windows(tr, cfg, 0)
    assert len(w["heading"]) == sum(len(t) - 1 for t in tr)
    # Online alignment: the history ends at t − 1 and future step 0 is frame t.
    boxes = tr[0]
    first = trajectory_window(boxes, 1, cfg.history_len, cfg.horizon, 0)
    np.testing.assert_allclose(first["history"][-1], boxes[0].center[:2] / 10, rtol=1e-6)
    np.testing.assert_allclose(first["future"][0], boxes[1].center[:2] / 10, rtol=1e-6)
    assert first["future_index"] == 0


def test_train_write_into_and_evaluate(trajectories, tmp_path):
    # A tiny Stage 1 file to write the IMM into.
    model = train.TrajTrackTrain(preset("lite-pedestrian"), train_imm.imm_config(3))
    stage1_file = tmp_path / "s1.safetensors"
    train.export(model, stage1_file)
    out = tmp_path / "with-imm.safetensors"
    torch.manual_seed(0)
    result = train_imm.main(["--trajectories", str(trajectories), "--category", "car", "--alignment", "0",
                             "--max-steps", "12", "--batch-size", "32", "--log-every", "4",
                             "--checkpoint", str(tmp_path / "imm.pt"), "--into", str(stage1_file),
                             "--export", str(out), "--evaluate", str(trajectories)])
    assert result["training"]["step"] == 12
    assert result["training"]["mean_weight"] == 1.0  # the prior-mean loss is on by default
    before, after = load_file(str(stage1_file)), load_file(str(out))
    assert before.keys() == after.keys()
    for k in before:
        if not k.startswith("imm."):
            assert torch.equal(before[k], after[k]), k
    imm = train_imm.load_imm(out)
    assert imm.cfg.alignment["current_future_index"] == 0
    ev = result["evaluation"][0]
    assert ev["windows"] > 0 and ev["cv_ade_m"] > 0 and np.isfinite(ev["mean_ade_m"])
    # Without --trajectories, --weights' IMM, config and record are copied
    # into a Stage 1 file as they are (Stage 1 trained alone from a shipped file).
    copied = tmp_path / "copied.safetensors"
    train_imm.main(["--weights", str(out), "--into", str(stage1_file), "--export", str(copied)])
    got = load_file(str(copied))
    assert got.keys() == after.keys()
    assert all(torch.equal(got[k], after[k]) for k in got)
    with safe_open(str(copied), "pt") as f, safe_open(str(out), "pt") as g:
        assert f.metadata() == g.metadata()
    # Resuming continues the step count.
    again = train_imm.main(["--trajectories", str(trajectories), "--category", "car", "--max-steps", "14",
                            "--batch-size", "32", "--checkpoint", str(tmp_path / "imm.pt"), "--resume"])
    assert again["training"]["step"] == 14


def test_checkpoint_is_written_during_the_run(trajectories, tmp_path, monkeypatch):
    # --checkpoint-minutes 0: a checkpoint after every step, not only at the
    # end, so a killed run resumes near where it stopped. The run is "killed"
    # by making the final save fail; the periodic saves must still be there.
    saves = []
    real = train_imm.save_checkpoint

    def counting(path, imm, optim, state, run_s):
        saves.append(state["step"])
        if state["step"] == 5 and len(saves) > 5:
            raise KeyboardInterrupt  # the end-of-run save of step 5
        real(path, imm, optim, state, run_s)

    monkeypatch.setattr(train_imm, "save_checkpoint", counting)
    ck = tmp_path / "imm.pt"
    with pytest.raises(KeyboardInterrupt):
        train_imm.main(["--trajectories", str(trajectories), "--category", "car", "--max-steps", "5",
                        "--batch-size", "16", "--checkpoint", str(ck), "--checkpoint-minutes", "0"])
    assert saves[:4] == [1, 2, 3, 4]
    state = torch.load(ck, weights_only=False)["state"]
    assert state["step"] >= 4 and state["elapsed_s"] > 0


def test_heading_frame_run_with_the_distance_loss_and_noisy_histories(trajectories, tmp_path):
    # The recipe of the fourth session of 2026-12-22: it starts at constant
    # velocity, trains, and its record says how.
    result = train_imm.main(["--trajectories", str(trajectories), "--category", "car", "--max-steps", "6",
                             "--batch-size", "16", "--frame", "heading_residual", "--mean-weight", "10",
                             "--mean-norm", "euclidean", "--history-noise", "0.1",
                             "--checkpoint", str(tmp_path / "imm.pt"), "--evaluate", str(trajectories)])
    record = result["training"]
    assert record["frame"] == "heading_residual" and record["mean_norm"] == "euclidean"
    assert record["history_noise_m"] == 0.1 and record["step"] == 6
    ev = result["evaluation"][0]
    assert np.isfinite(ev["mean_ade_m"]) and ev["mean_ade_m"] != ev["cv_ade_m"]  # it moved off CV


@pytest.fixture(scope="module")
def car_trajectories(tmp_path_factory):
    """20 scenes: enough car windows for the head's collapse to show."""
    return simulate_trajectories(tmp_path_factory, 20, 40)


@pytest.mark.parametrize("lr", [None, "1e-3"])
def test_the_heading_frame_head_stays_live_at_its_default_rate(car_trajectories, lr):
    # At the released 1e-3 nearly every unit of the decoder's out_mlp dies
    # within a hundred steps in the heading frame (all of them on the full
    # training set, where the IMM then stays exactly at constant velocity);
    # the frame's default rate (1e-4) keeps most of them live. Measured
    # 2026-12-24, seed 0: 0.054 and 0.718 after 120 and 60 steps.
    args = ["--trajectories", str(car_trajectories), "--category", "car", "--max-steps", "80",
            "--batch-size", "64", "--frame", "heading_residual", "--mean-weight", "10",
            "--mean-norm", "euclidean", "--log-every", "1000", "--seed", "0"]
    torch.manual_seed(0)
    record = train_imm.main(args + (["--lr", lr] if lr else []))["training"]
    print(f"lr {record['lr']}: live share of out_mlp {record['head_live']:.3f}")
    if lr is None:
        assert record["lr"] == 1e-4 and record["head_live"] > 0.3, record
    else:
        assert record["lr"] == 1e-3 and record["head_live"] < 0.15, record


def test_warmup_ramps_the_rate_and_then_holds_it():
    rates = [train_imm.warmed_up_rate(1e-3, s, 4) for s in range(6)]
    np.testing.assert_allclose(rates, [2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3, 1e-3])
    assert train_imm.warmed_up_rate(1e-3, 0, 0) == 1e-3


def test_prior_mean_only_run_without_dropout(trajectories, tmp_path):
    # The fast recipe of 2026-12-24: the released losses weighted 0, no
    # dropout, a warmed-up 1e-3. The record says so, and the prior mean
    # moved off constant velocity (`set_dropout` has its own test).
    result = train_imm.main(["--trajectories", str(trajectories), "--category", "car", "--max-steps", "6",
                             "--batch-size", "16", "--frame", "heading_residual", "--variant", "mlp",
                             "--lr", "1e-3", "--warmup-steps", "3", "--dropout", "0", "--cvae-weight", "0",
                             "--mean-weight", "10", "--mean-norm", "euclidean", "--evaluate", str(trajectories)])
    record = result["training"]
    assert (record["cvae_weight"], record["dropout"], record["warmup_steps"], record["step"]) == (0, 0, 3, 6)
    ev = result["evaluation"][0]
    assert np.isfinite(ev["mean_ade_m"]) and ev["mean_ade_m"] != ev["cv_ade_m"]


def test_a_longer_history_trains_and_travels_in_the_file(trajectories, tmp_path):
    # --history-len 8: the windows hold 8 boxes, the file's config says 8,
    # and constant velocity (the newest two boxes) scores the same windows
    # as with the preset's 4.
    model = train.TrajTrackTrain(preset("lite-pedestrian"), train_imm.imm_config(0))
    stage1_file = tmp_path / "s1.safetensors"
    train.export(model, stage1_file)
    out = tmp_path / "h8.safetensors"
    result = train_imm.main(["--trajectories", str(trajectories), "--category", "car", "--max-steps", "4",
                             "--batch-size", "16", "--frame", "heading_residual", "--variant", "mlp",
                             "--history-len", "8", "--cvae-weight", "0", "--mean-weight", "10",
                             "--into", str(stage1_file), "--export", str(out), "--evaluate", str(trajectories)])
    assert result["training"]["history_len"] == 8
    imm = train_imm.load_imm(out)
    assert imm.cfg.history_len == 8
    w = train_imm.windows(train_imm.read_trajectories([trajectories], "car"), imm.cfg, 0)
    assert w["history"].shape[1:] == (8, 2)
    short = train_imm.main(["--evaluate", str(trajectories), "--category", "car", "--frame", "heading_residual",
                            "--variant", "mlp"])
    long_ev, short_ev = result["evaluation"][0], short["evaluation"][0]
    assert long_ev["windows"] == short_ev["windows"]
    assert long_ev["cv_ade_m"] == pytest.approx(short_ev["cv_ade_m"], rel=1e-6)


@pytest.mark.parametrize("bad", [["--cvae-weight", "0", "--mean-weight", "0"], ["--dropout", "1"],
                                 ["--dropout", "-0.1"], ["--history-len", "1"]])
def test_nothing_to_train_and_bad_dropout_are_refused(trajectories, bad):
    with pytest.raises(SystemExit):
        train_imm.main(["--trajectories", str(trajectories)] + bad)


def test_history_len_is_refused_beside_a_files_config(trajectories, tmp_path):
    model = train.TrajTrackTrain(preset("lite-pedestrian"), train_imm.imm_config(0))
    path = tmp_path / "s1.safetensors"
    train.export(model, path)
    with pytest.raises(SystemExit):
        train_imm.main(["--weights", str(path), "--history-len", "8", "--evaluate", str(trajectories)])


def test_set_dropout_reaches_every_dropout_module():
    imm = train_imm.IMM(train_imm.imm_config(0))
    train_imm.set_dropout(imm, 0.0)
    ps = [m.p for m in imm.modules() if isinstance(m, torch.nn.Dropout)]
    assert ps and all(p == 0.0 for p in ps)
