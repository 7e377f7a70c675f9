"""Checkpoint reading and resume state: a damaged file is a clear error, a bug stays a bug."""

import pytest
import torch

from mtrmap.errors import MtrmapError
from mtrmap.models.checkpoint import META, STATE, WEIGHTS, load_weights, read_meta
from mtrmap.train import checkpoint as train_checkpoint
from mtrmap.train.checkpoint import load_state, save_checkpoint


def _model(seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    return torch.nn.Linear(3, 2)


@pytest.fixture
def ckpt(tmp_path):
    state = {"step": 7, "optimizer": {"lr": torch.tensor(0.1)}}
    save_checkpoint(tmp_path / "ckpt", _model(0), {"kind": "teacher"}, state)
    return tmp_path / "ckpt"


def test_a_saved_checkpoint_reads_back(ckpt):
    assert read_meta(ckpt)["kind"] == "teacher" and load_state(ckpt)["step"] == 7
    model = _model(1)
    assert not torch.equal(model.weight, _model(0).weight)
    load_weights(ckpt, model)
    assert torch.equal(model.weight, _model(0).weight)


def _damage(path, how):
    data = path.read_bytes()
    path.write_bytes({"empty": b"", "truncated": data[: len(data) // 2], "text": b"hello"}[how])


@pytest.mark.parametrize("how", ["empty", "truncated", "text"])
def test_a_damaged_state_is_a_clear_error(ckpt, how):
    _damage(ckpt / STATE, how)
    with pytest.raises(MtrmapError, match=f"{STATE} is corrupt"):
        load_state(ckpt)


@pytest.mark.parametrize("how", ["empty", "truncated", "text"])
def test_damaged_weights_and_metadata_are_clear_errors(ckpt, how):
    _damage(ckpt / WEIGHTS, how)
    with pytest.raises(MtrmapError, match=f"{WEIGHTS} is corrupt"):
        load_weights(ckpt, torch.nn.Linear(3, 2))
    _damage(ckpt / META, how)
    with pytest.raises(MtrmapError, match="is corrupt"):
        read_meta(ckpt)


def test_a_bug_while_loading_the_state_is_not_reported_as_a_corrupt_file(ckpt, monkeypatch):
    def buggy(*args, **kwargs):
        raise TypeError("a bug, not a damaged file")

    monkeypatch.setattr(train_checkpoint.torch, "load", buggy)
    with pytest.raises(TypeError, match="a bug"):
        load_state(ckpt)
