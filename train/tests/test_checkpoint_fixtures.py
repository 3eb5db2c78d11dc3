"""The committed listings of tests/fixtures/convert/ are what
convert_checkpoint.py writes today for a synthetic official checkpoint of
every category preset (the Rust test tests/model/checkpoint_conversion.rs loads
files written from them)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from make_checkpoint_fixtures import FIXTURES, OFFICIAL_PRESETS, convert_synthetic  # noqa: E402
from trajtrack_ref.stage1 import preset  # noqa: E402


def test_every_official_preset_has_a_listing():
    listed = sorted(p.stem for p in FIXTURES.glob("*.txt"))
    assert listed == sorted(OFFICIAL_PRESETS)
    for name in OFFICIAL_PRESETS:
        assert preset(name).name == name


@pytest.mark.parametrize("name", OFFICIAL_PRESETS)
def test_conversion_matches_the_listing(tmp_path, name):
    text = convert_synthetic(name, tmp_path)
    assert text == (FIXTURES / f"{name}.txt").read_text()
    lines = text.splitlines()
    assert lines[1].startswith("config {")
    tensors = lines[2:]
    # Nothing of the training loss survives; Stage 1 and the IMM do.
    assert not any(" head.criterion." in t for t in tensors)
    assert any(" imm." in t for t in tensors)
    assert any(t.startswith("I64 ") and t.endswith("num_batches_tracked []") for t in tensors)
    assert all(t.split()[0] in ("F32", "I64") for t in tensors)
    assert list(tmp_path.iterdir()) == []
