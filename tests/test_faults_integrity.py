"""Integrity (issue 12): corrupt weights and shards are refused, damaged files are errors that
name them, and the dataset check is cached by (size, mtime_ns) outside the dataset folder."""

import hashlib
import json
import os
import shutil
import struct

import numpy as np
import pytest
import torch

from mtrmap.cli import main
from mtrmap.data import dataset as dataset_module
from mtrmap.data.dataset import (
    MANIFEST,
    Dataset,
    load_dataset_tile,
    read_table,
    save_dataset_tile,
    write_table,
)
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import save_npz
from mtrmap.models.checkpoint import (
    FILES_SHA256,
    META,
    STATE,
    WEIGHTS,
    load_weights,
    weights_sha256,
)
from mtrmap.models.registry import load_model
from mtrmap.pretrained import pretrained_student, pretrained_teacher
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig
from mtrmap.train.checkpoint import load_state, save_checkpoint
from mtrmap.workflows.release import copy_checkpoint

PLAN = PlanConfig(samples=24, shard_size=12, edge_margin_m=1.2, force_split="test")


pytestmark = pytest.mark.usefixtures("cache_dir")  # a user cache of its own per test


@pytest.fixture(scope="module")
def tiles(tmp_path_factory):
    out = tmp_path_factory.mktemp("integrity_tiles")
    write_tiles(out, TileConfig(size_m=4.0), 1, seed=3, workers=1)
    return out


@pytest.fixture(scope="module")
def finished(tiles, tmp_path_factory):
    """A test-only dataset of 24 samples in 2 shards (the simulator reads its shards back
    before the manifest exists: that path works unchecked)."""
    out = tmp_path_factory.mktemp("integrity_data") / "data"
    return simulate_dataset(tiles, out, SimulateConfig(plan=PLAN), workers=1)


@pytest.fixture
def data(finished, tmp_path):
    """A private copy of the dataset, for a test to damage."""
    return shutil.copytree(finished, tmp_path / "data")


def _one_line_error(capsys, *fragments) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err
    return err


# --- checkpoints ------------------------------------------------------------------------------


@pytest.mark.parametrize("checkpoint", [pretrained_student, pretrained_teacher])
def test_shipped_checkpoints_record_the_sha256_of_their_files(checkpoint):
    """Every file a shipped checkpoint holds besides checkpoint.json, and only those: the
    weights, and the student's ONNX export the runtime install maps with."""
    folder = checkpoint()
    meta = json.loads((folder / META).read_text())
    files = sorted(p.name for p in folder.iterdir() if p.name != META)
    assert sorted(meta[FILES_SHA256]) == files and WEIGHTS in files
    for name in files:
        assert meta[FILES_SHA256][name] == hashlib.sha256((folder / name).read_bytes()).hexdigest()


def _flip_data_byte(path, offset_from_header=100):
    """Flip one byte in the tensor data of a safetensors file (its header still parses)."""
    data = bytearray(path.read_bytes())
    header_bytes = 8 + struct.unpack("<Q", data[:8])[0]
    data[header_bytes + offset_from_header] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.fixture
def student_copy(tmp_path):
    dst = tmp_path / "student"
    dst.mkdir()
    for name in (META, WEIGHTS):
        shutil.copyfile(pretrained_student() / name, dst / name)
    return dst


@pytest.fixture
def elevation(tmp_path):
    heights = np.random.default_rng(0).normal(size=(80, 80)).astype(np.float32) * 0.02
    path = tmp_path / "elev.npz"
    save_npz(path, {"heights": heights, "resolution": np.float64(0.04)})
    return path


@pytest.mark.parametrize("backend", ["auto", "torch"])
def test_map_refuses_weights_with_a_flipped_byte(
    student_copy, elevation, tmp_path, capsys, backend
):
    _flip_data_byte(student_copy / WEIGHTS)
    out = tmp_path / "out.npz"
    args = ["map", str(elevation), "--out", str(out), "--model", str(student_copy)]
    assert main([*args, "--backend", backend]) == 2
    _one_line_error(capsys, str(student_copy / WEIGHTS), "corrupt", "SHA-256")
    assert not out.exists()


def test_map_with_an_intact_copy_of_the_weights_works(student_copy, elevation, tmp_path):
    out = tmp_path / "out.npz"
    args = ["map", str(elevation), "--out", str(out), "--model", str(student_copy)]
    assert main([*args, "--backend", "torch"]) == 0 and out.is_file()


def test_a_flipped_byte_still_parses_so_only_the_checksum_catches_it(student_copy):
    meta = json.loads((student_copy / META).read_text())
    del meta[FILES_SHA256]  # a checkpoint saved before checksums were recorded
    (student_copy / META).write_text(json.dumps(meta))
    intact = load_model(student_copy).state_dict()
    _flip_data_byte(student_copy / WEIGHTS)
    flipped = load_model(student_copy).state_dict()  # accepted, unchecked: nothing recorded
    assert any(not torch.equal(intact[k], flipped[k]) for k in intact)


def test_truncated_weights_without_a_checksum_are_a_clear_error(student_copy):
    meta = json.loads((student_copy / META).read_text())
    del meta[FILES_SHA256]
    (student_copy / META).write_text(json.dumps(meta))
    data = (student_copy / WEIGHTS).read_bytes()
    (student_copy / WEIGHTS).write_bytes(data[: len(data) // 2])
    with pytest.raises(MtrmapError, match="not a readable safetensors file"):
        load_model(student_copy)


def _tiny_checkpoint(path, seed=0, state=None):
    torch.manual_seed(seed)
    save_checkpoint(path, torch.nn.Linear(40, 30), {"kind": "teacher"}, state)
    return path


def test_saved_checkpoints_record_and_check_weights_and_state(tmp_path):
    state = {"step": 3, "moments": torch.arange(2000, dtype=torch.float32)}
    ckpt = _tiny_checkpoint(tmp_path / "last", state=state)
    sums = json.loads((ckpt / META).read_text())[FILES_SHA256]
    for name in (WEIGHTS, STATE):
        assert sums[name] == hashlib.sha256((ckpt / name).read_bytes()).hexdigest()
    data = bytearray((ckpt / STATE).read_bytes())
    at = data.find(np.float32(1234.0).tobytes())  # a value inside the moments tensor
    data[at] ^= 0x01
    (ckpt / STATE).write_bytes(bytes(data))
    with pytest.raises(MtrmapError, match=f"{STATE} is corrupt: its SHA-256"):
        load_state(ckpt)
    _flip_data_byte(ckpt / WEIGHTS)
    with pytest.raises(MtrmapError, match=f"{WEIGHTS} is corrupt: its SHA-256"):
        load_weights(ckpt, torch.nn.Linear(40, 30))


def test_ship_records_the_sha256_of_the_weights_it_copies(tmp_path):
    src = _tiny_checkpoint(tmp_path / "run" / "best", state={"step": 1})
    meta = json.loads((src / META).read_text())
    del meta[FILES_SHA256]  # a run trained before checksums were recorded
    (src / META).write_text(json.dumps(meta))
    copy_checkpoint(src, tmp_path / "shipped")
    shipped = json.loads((tmp_path / "shipped" / META).read_text())
    actual = hashlib.sha256((tmp_path / "shipped" / WEIGHTS).read_bytes()).hexdigest()
    assert (
        shipped[FILES_SHA256] == {WEIGHTS: actual} and not (tmp_path / "shipped" / STATE).exists()
    )
    checked = _tiny_checkpoint(tmp_path / "run2" / "best")
    _flip_data_byte(checked / WEIGHTS)
    with pytest.raises(MtrmapError, match="corrupt"):
        copy_checkpoint(checked, tmp_path / "shipped2")
    assert not (tmp_path / "shipped2").exists()


def test_an_onnx_export_of_other_weights_is_not_used(tmp_path):
    pytest.importorskip("onnxruntime")
    from mtrmap.mapping import export
    from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig

    cfg = MultiTCNNConfig(width=8)
    meta = {"kind": "student", "model": {"width": 8}, "resolution": 0.04}
    for name, seed in (("a", 0), ("b", 1)):
        torch.manual_seed(seed)
        save_checkpoint(tmp_path / name, MultiTCNN(cfg), meta)
    export.export_onnx(tmp_path / "a")  # a/student.onnx, as `mtrmap export` writes it
    assert (tmp_path / "a" / export.ONNX_NAME).is_file()
    for name in (META, WEIGHTS):  # b's weights copied over a's, a's export left behind
        shutil.copyfile(tmp_path / "b" / name, tmp_path / "a" / name)
    session = export.onnx_session(tmp_path / "a")
    stamp = session.get_modelmeta().custom_metadata_map[export.WEIGHTS_KEY]
    assert stamp == weights_sha256(tmp_path / "b")
    heights = np.random.default_rng(1).normal(size=(1, 60, 60)).astype(np.float32) * 0.1
    with torch.no_grad():
        ref = load_model(tmp_path / "b")(torch.from_numpy(heights)).numpy()
    assert np.abs(session.run(None, {"heights": heights})[0] - ref).max() < 1e-4


# --- datasets ---------------------------------------------------------------------------------


def _change_a_value(path):
    """Rewrite a shard with one label changed: still valid Parquet, different samples."""
    table = read_table(path)
    table["label"] = table["label"].copy()
    table["label"][0] = 1 - table["label"][0]
    write_table(path, table)


def _first_shard(root, split=None):
    shards = json.loads((root / MANIFEST).read_text())["shards"]
    return root / "shards" / next(s["file"] for s in shards if split in (None, s["split"]))


def test_a_changed_shard_is_refused_by_samples(data):
    shard = _first_shard(data)
    _change_a_value(shard)
    read_table(shard)  # it still parses: only the checksum tells
    with pytest.raises(MtrmapError, match="does not match its checksum") as err:
        Dataset(data).samples("test")
    assert str(shard) in str(err.value) and "mtrmap simulate" in str(err.value)


@pytest.mark.parametrize("command", [["info"], ["info", "--verify"], ["evaluate"]])
def test_a_changed_shard_is_refused_by_info_and_evaluate(data, capsys, command):
    _change_a_value(_first_shard(data))
    if command[0] == "evaluate":
        args = ["evaluate", "--model", "default", "--data", str(data), "--split", "test"]
    else:
        args = [*command[:1], str(data), *command[1:]]
    assert main(args) == 2
    _one_line_error(capsys, str(_first_shard(data)), "does not match its checksum")


def test_a_changed_tile_is_refused(data):
    ds = Dataset(data)
    emap, kind_map, kinds = load_dataset_tile(ds.tiles[0].path)
    save_dataset_tile(ds.tiles[0].path, emap.replace(heights=emap.heights + 0.01), kind_map, kinds)
    with pytest.raises(MtrmapError, match="does not match its checksum") as err:
        ds.tile(0)
    assert str(ds.tiles[0].path) in str(err.value)


def test_a_missing_shard_is_named_and_simulate_regenerates_it(data, tiles):
    shard = _first_shard(data)
    shard.unlink()
    with pytest.raises(MtrmapError, match="is missing") as err:
        Dataset(data).samples()
    assert str(shard) in str(err.value)
    simulate_dataset(tiles, data, SimulateConfig(plan=PLAN), workers=1)  # what it advises
    Dataset(data).verify()


def _counting_hash(monkeypatch):
    calls = []
    real = dataset_module.sha256_bytes

    def counted(data):
        calls.append(len(data))
        return real(data)

    monkeypatch.setattr(dataset_module, "sha256_bytes", counted)
    return calls


def test_the_check_is_cached_by_size_and_mtime_outside_the_dataset(data, monkeypatch, cache_dir):
    before = sorted(p.relative_to(data) for p in data.rglob("*"))
    calls = _counting_hash(monkeypatch)
    ds = Dataset(data)
    reference = ds.samples()
    assert len(calls) == 2  # both shards hashed once
    ds.samples()
    Dataset(data).samples()  # a new reader (process) uses the persisted check
    ds.tile(0)
    assert len(calls) == 3  # ... and only the tile was new
    assert sorted(p.relative_to(data) for p in data.rglob("*")) == before
    assert list((cache_dir / "dataset_checks").glob("*.json"))
    shard = _first_shard(data)
    st = shard.stat()
    os.utime(shard, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # touched, same bytes
    again = Dataset(data).samples()
    assert len(calls) == 4 and np.array_equal(again["label"], reference["label"])
    _change_a_value(shard)  # new bytes, new mtime
    with pytest.raises(MtrmapError, match="does not match its checksum"):
        Dataset(data).samples()
    assert len(calls) == 5


def test_verify_hashes_every_file_again(data, monkeypatch):
    calls = _counting_hash(monkeypatch)
    ds = Dataset(data)
    ds.samples()
    ds.verify()
    assert len(calls) == 2 + 3  # 2 shards read, then 2 shards and 1 tile verified


# --- damaged files ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "damage",
    [
        lambda d: d[:-8] + b"\0" * 8,  # footer length and magic
        lambda d: d[:-30] + bytes(b ^ 0xFF for b in d[-30:-8]) + d[-8:],  # footer metadata
        lambda d: d[: len(d) // 2],
        lambda d: b"",
    ],
    ids=["magic", "footer", "truncated", "empty"],
)
def test_a_damaged_parquet_file_is_an_error_naming_it(data, damage):
    shard = _first_shard(data)
    shard.write_bytes(damage(shard.read_bytes()))
    with pytest.raises(MtrmapError, match="damaged or not a Parquet") as err:
        read_table(shard)
    assert str(shard) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "damage",
    [
        lambda d: d[: len(d) // 2],
        lambda d: d[:200] + bytes(b ^ 0xFF for b in d[200:240]) + d[240:],
        lambda d: b"",
        lambda d: b"not a zip archive",
    ],
    ids=["truncated", "flipped", "empty", "text"],
)
def test_a_damaged_tile_is_an_error_naming_it(data, damage):
    tile = Dataset(data).tiles[0].path
    tile.write_bytes(damage(tile.read_bytes()))
    with pytest.raises(MtrmapError, match="damaged or not an mtrmap tile") as err:
        load_dataset_tile(tile)
    assert str(tile) in str(err.value)


@pytest.mark.parametrize("text", ['{"tiles": [', "", "[]", '{"tiles": 3}'])
def test_a_damaged_manifest_is_an_error_naming_it(data, capsys, text):
    (data / MANIFEST).write_text(text)
    with pytest.raises(MtrmapError, match=MANIFEST):
        Dataset(data)
    assert main(["info", str(data)]) == 2
    _one_line_error(capsys, str(data / MANIFEST))


def test_training_refuses_a_corrupt_resume_checkpoint_and_a_changed_shard(tmp_path):
    from mtrmap.models.unitrat import UniTraTConfig
    from mtrmap.train.loop import TrainConfig
    from mtrmap.train.teacher import TeacherConfig, train_teacher

    write_tiles(tmp_path / "tiles", TileConfig(size_m=4.0), 3, seed=3, workers=1)  # 3 splits
    plan = PlanConfig(samples=36, shard_size=12, edge_margin_m=1.2)
    data = simulate_dataset(tmp_path / "tiles", tmp_path / "d", SimulateConfig(plan=plan), 1)
    model = UniTraTConfig(token_patch=5, embed_dim=32, mlp_dim=64, depth=1, heads=2)
    cfg = TeacherConfig(model=model, train=TrainConfig(epochs=1, batch_size=8))
    train_teacher(data, tmp_path / "run", cfg)
    last = tmp_path / "run" / "last"
    _flip_data_byte(last / WEIGHTS)
    with pytest.raises(MtrmapError, match="corrupt: its SHA-256") as err:
        train_teacher(data, tmp_path / "run", cfg)  # resumes from RUN/last
    assert str(last / WEIGHTS) in str(err.value)
    _change_a_value(_first_shard(data, "train"))
    with pytest.raises(MtrmapError, match="does not match its checksum"):
        train_teacher(data, tmp_path / "run2", cfg)
