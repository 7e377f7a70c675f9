"""MTrMap generation: grid, unknown propagation, clear errors, real files, ONNX agreement."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import REAL_FILES
from mtrmap.config import to_dict
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig
from mtrmap.train.checkpoint import save_checkpoint


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """A student checkpoint with random weights (mapping mechanics do not need training)."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "student"
    cfg = MultiTCNNConfig(width=8)
    save_checkpoint(
        path, MultiTCNN(cfg), {"kind": "student", "model": to_dict(cfg), "resolution": 0.04}
    )
    return path


def flat_map(rows=80, cols=90, res=0.04):
    return ElevationMap.from_array(np.zeros((rows, cols), np.float32), res, origin=(3.0, -2.0))


def test_output_has_the_input_grid_and_nan_border(student):
    mtr = MTrMapper.from_checkpoint(student)(flat_map())
    assert mtr.trav.shape == (8, 80, 90) and mtr.origin == (3.0, -2.0)
    assert np.isnan(mtr.trav[:, :22]).all() and np.isnan(mtr.trav[:, :, -22:]).all()
    assert np.isfinite(mtr.trav[:, 22:-22, 22:-22]).all()


def test_unknown_input_makes_its_receptive_field_unknown(student):
    emap = flat_map(100, 100)
    h = emap.heights.copy()
    h[50, 50] = np.nan
    mtr = MTrMapper.from_checkpoint(student)(emap.replace(heights=h))
    assert np.isnan(mtr.trav[:, 28:73, 28:73]).all()
    assert np.isfinite(mtr.trav[:, 22:28, 22:28]).all()
    filled = MTrMapper.from_checkpoint(student).map(emap.replace(heights=h), fill_holes_cells=4)
    assert filled.filled[50, 50] and np.isfinite(filled.mtrmap.trav[:, 50, 50]).all()


def test_map_values_match_the_network_on_a_patch(student):
    rng = np.random.default_rng(0)
    emap = ElevationMap.from_array(rng.normal(size=(60, 70)).astype(np.float32) * 0.05, 0.04)
    mapper = MTrMapper.from_checkpoint(student)
    mtr = mapper(emap)
    patch = emap.heights[10 - 22 + 22 : 10 + 23 + 22, 30 - 22 : 30 + 23]
    single = mapper.probabilities(patch)[:, 0, 0]
    np.testing.assert_allclose(mtr.trav[:, 32, 30], single, atol=1e-5)


@pytest.mark.parametrize(
    "emap, message",
    [
        (flat_map(30, 90), "at least 45"),
        (flat_map(res=0.03), "resample"),
        (ElevationMap.from_array(np.full((60, 60), np.nan), 0.04), "no known heights"),
    ],
)
def test_bad_maps_get_clear_errors(student, emap, message):
    with pytest.raises(MtrmapError, match=message):
        MTrMapper.from_checkpoint(student)(emap)


def test_onnx_backend_gives_the_pytorch_map(student):
    pytest.importorskip("onnxruntime")
    rng = np.random.default_rng(1)
    emap = ElevationMap.from_array(rng.normal(size=(120, 140)).astype(np.float32) * 0.05, 0.04)
    a = MTrMapper.from_checkpoint(student, precision="fp32")(emap).trav
    b = MTrMapper.from_checkpoint(student, backend="onnx")(emap).trav
    assert np.nanmax(np.abs(a - b)) < 1e-4


def test_bf16_maps_stay_close_to_fp32(student):
    rng = np.random.default_rng(2)
    emap = ElevationMap.from_array(rng.normal(size=(100, 100)).astype(np.float32) * 0.05, 0.04)
    a = MTrMapper.from_checkpoint(student, precision="fp32")(emap).trav
    b = MTrMapper.from_checkpoint(student, precision="bf16")(emap).trav
    assert 0 < np.nanmax(np.abs(a - b)) < 0.02


# Real files too small for the 45-cell receptive field (the grid_map demo is 1.2 m wide) or far
# too coarse (a 2 m landscape DEM) must be refused with a message; every other one is mapped.
REFUSED = {
    "grid_map/grid_map.bag": "at least 45",
    "grid_map/grid_map_bag_ros2": "at least 45",
    "terrain_navigation/hinwil.tif": "cells",
}


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_map_command_on_every_real_file(real_data, student, tmp_path, name):
    opts = REAL_FILES[name]
    args = [
        sys.executable,
        "-m",
        "mtrmap",
        "map",
        str(real_data / name),
        "--out",
        str(tmp_path / "m.npz"),
        "--model",
        str(student),
        "--resample",
        "0.04",
        "--fill-holes",
        "400",
    ]
    if "height_range" in opts:
        args += [
            "--resolution",
            str(opts["resolution"]),
            "--height-range",
            *map(str, opts["height_range"]),
            "--png-layout",
            opts["png_layout"],
        ]
    result = subprocess.run(args, capture_output=True, text=True, timeout=300)
    if name in REFUSED:
        assert result.returncode == 2 and REFUSED[name] in result.stderr
        assert not (tmp_path / "m.npz").exists()
        return
    assert result.returncode == 0, result.stderr
    with np.load(tmp_path / "m.npz") as data:
        trav, filled = data["trav"], data["filled"]
        assert trav.shape[0] == 8 and trav.shape[1:] == filled.shape
        known = np.isfinite(trav)
        assert (known == known[0]).all()  # a cell is known in all 8 directions or in none
        assert ((trav[known] >= 0) & (trav[known] <= 1)).all()


def _fresh_student(folder):
    """A copy of a random-weight student checkpoint, without any exported ONNX file."""
    torch.manual_seed(0)
    cfg = MultiTCNNConfig(width=8)
    meta = {"kind": "student", "model": to_dict(cfg), "resolution": 0.04}
    save_checkpoint(folder / "student", MultiTCNN(cfg), meta)
    return folder / "student"


def test_onnx_export_beyond_its_bound_is_refused_and_not_written(tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    from mtrmap.mapping import export

    path, diff = export.export_onnx(_fresh_student(tmp_path))
    assert path.is_file() and diff <= export.MAX_LOGIT_DIFFERENCE
    path.unlink()
    for wrong in (1e-2, float("nan")):
        monkeypatch.setattr(export, "max_difference", lambda *args, d=wrong: d)
        with pytest.raises(MtrmapError, match="differs from PyTorch by"):
            export.export_onnx(tmp_path / "student")
        assert sorted(p.name for p in (tmp_path / "student").iterdir()) == [
            "checkpoint.json",
            "model.safetensors",
        ]


def test_onnx_session_exports_into_the_user_cache_never_the_checkpoint(tmp_path, monkeypatch):
    """Mapping with the ONNX backend must not write into a checkpoint: the shipped one is the
    installed package."""
    pytest.importorskip("onnxruntime")
    from mtrmap.mapping import export
    from mtrmap.models.checkpoint import weights_sha256

    monkeypatch.setenv("MTRMAP_CACHE_DIR", str(tmp_path / "cache"))
    student = _fresh_student(tmp_path)
    before = sorted(p.name for p in student.iterdir())
    export.onnx_session(student)
    assert sorted(p.name for p in student.iterdir()) == before
    cached = export.cached_export_path(weights_sha256(student))
    assert cached.is_file() and cached.is_relative_to(tmp_path / "cache")
    stamp = cached.stat().st_mtime_ns
    export.onnx_session(student)  # the second session reuses the export
    assert cached.stat().st_mtime_ns == stamp


def test_onnx_session_without_a_writable_cache_leaves_no_temporary_folder(tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    import tempfile

    from mtrmap.mapping import export

    monkeypatch.setenv("MTRMAP_CACHE_DIR", str(tmp_path / "cache"))
    student = _fresh_student(tmp_path)
    real = export.export_onnx

    def read_only(checkpoint, path=None, **kw):  # a read-only home: the cache takes no files
        if Path(path).is_relative_to(tmp_path / "cache"):
            raise PermissionError(f"{path} is read-only")
        return real(checkpoint, path, **kw)

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(export, "export_onnx", read_only)
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    session = export.onnx_session(student)
    heights = np.zeros((1, 60, 60), np.float32)
    assert session.run(None, {"heights": heights})[0].shape == (1, 16, 16, 16)
    assert list(scratch.iterdir()) == [] and not (student / export.ONNX_NAME).exists()


def test_mapper_threads_apply_only_while_it_maps(student):
    before = torch.get_num_threads()
    wanted = 1 if before != 1 else 2
    mapper = MTrMapper.from_checkpoint(student, threads=wanted, precision="fp32")
    assert torch.get_num_threads() == before  # constructing a mapper changes nothing
    seen = []
    engine = mapper._engine  # the torch engine's model, counted
    model = engine.model

    def forward(x):
        seen.append(torch.get_num_threads())
        return model(x)

    engine.model = forward
    mapper(flat_map())
    assert seen == [wanted] and torch.get_num_threads() == before


def test_a_mapper_runs_any_engine_that_gives_logits():
    """MTrMapper's policy is the same for every engine (docs/api.md): an engine that says
    'logit 1 for traversable, 0 against' everywhere gives sigmoid(1) wherever the clean-map
    policy gives a value, and nothing within 22 cells of the edge."""

    class Constant:
        name, precision = "constant", "fp32"

        def logits(self, heights):
            out = np.zeros((16, heights.shape[1] - 44, heights.shape[2] - 44), np.float32)
            out[0::2] = 1.0
            return out

    mapper = MTrMapper(Constant(), 0.04, footprint_m=(0.82, 0.69))
    assert (mapper.backend, mapper.precision, mapper.mask_input) == ("constant", "fp32", False)
    trav = mapper(flat_map()).trav
    inner = trav[:, 22:-22, 22:-22]
    assert np.allclose(inner, 1 / (1 + np.exp(-1.0)))
    assert np.isnan(trav[:, :22]).all() and np.isnan(trav[:, :, -22:]).all()
