"""convert_checkpoint.py on synthetic mmengine checkpoints with exactly the
official key set and shapes (docs/stage1.md §8.1, docs/imm.md §9)."""

import json
import sys
from pathlib import Path

import pytest
import torch
from safetensors import safe_open

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import convert_checkpoint as cc  # noqa: E402
from make_checkpoint_fixtures import mmengine_checkpoint, official_state  # noqa: E402


def legacy(state: dict) -> dict:
    """spconv weights in the pre-version-2 layout [3, 3, 3, in, out]."""
    return {k: v.permute(1, 2, 3, 4, 0).contiguous() if v.ndim == 5 else v for k, v in state.items()}


@pytest.fixture(scope="module")
def car_state():
    return official_state("nuscenes-car")


def test_synthetic_checkpoint_has_the_official_counts(car_state):
    stage1 = {k: v for k, v in car_state.items() if not k.startswith(("imm.", "head.criterion."))}
    learnable = sum(v.numel() for k, v in stage1.items()
                    if not k.endswith(("running_mean", "running_var", "num_batches_tracked")))
    assert len(stage1) == 225 and learnable == 34_789_862
    assert sum(k.startswith("head.criterion.") for k in car_state) == 111
    imm = {k: v for k, v in car_state.items() if k.startswith("imm.")}
    assert len(imm) == 161
    assert sum(v.numel() for k, v in imm.items() if not k.endswith(".pe")) == 4_920_706


@pytest.mark.parametrize("layout", ["krsc", "legacy"])
def test_round_trip(tmp_path, car_state, layout):
    src = car_state if layout == "krsc" else legacy(car_state)
    path = tmp_path / "ckpt.pth"
    torch.save(mmengine_checkpoint(src), path)
    out = tmp_path / "out.safetensors"
    assert cc.main([str(path), str(out), "--preset", "nuscenes-car"]) == 0
    with safe_open(str(out), "pt") as f:
        keys = set(f.keys())
        expected = {k for k in car_state if not k.startswith("head.criterion.")}
        assert keys == expected
        for k in expected:
            assert torch.equal(f.get_tensor(k), car_state[k]), k  # layout restored to KRSC
        config = json.loads(f.metadata()["config"])
    assert config["stage1"]["name"] == "nuscenes-car"
    assert config["stage1"]["point_cloud_range"] == [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5]
    assert config["stage1"]["voxel_size"] == [0.075, 0.075, 0.15]
    assert config["imm"]["model_dim"] == 256


def test_pedestrian_without_imm(tmp_path):
    state = official_state("nuscenes-pedestrian", with_imm=False)
    tensors, meta = cc.convert(state, "nuscenes-pedestrian")
    assert not any(k.startswith("head.wlh_mlp") for k in tensors)
    assert set(json.loads(meta["config"])) == {"stage1"}


def test_mismatches_are_reported_together(car_state):
    state = dict(car_state)
    del state["fuse.conv.0.conv.weight"]
    state["head.extra.weight"] = torch.zeros(1)
    state["head.regression_head.9.bias"] = torch.zeros(7)
    with pytest.raises(cc.ConversionError) as err:
        cc.convert(state, "nuscenes-car")
    msg = str(err.value)
    assert "missing: fuse.conv.0.conv.weight" in msg
    assert "unexpected: head.extra.weight" in msg
    assert "head.regression_head.9.bias: expected [6], found [7]" in msg
    # The wrong preset for the checkpoint is a mismatch too, not a crash.
    with pytest.raises(cc.ConversionError):
        cc.convert(car_state, "nuscenes-pedestrian")


def test_non_finite_and_unreadable_inputs(tmp_path, car_state):
    state = dict(car_state)
    state["head.regression_head.9.bias"] = torch.full((6,), float("nan"))
    with pytest.raises(cc.ConversionError, match="non-finite"):
        cc.convert(state, "nuscenes-car")
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a checkpoint")
    assert cc.main([str(bad), str(tmp_path / "x.safetensors"), "--preset", "nuscenes-car"]) == 1
