"""Bad input at the edge (issue 12, sections 4 and 5): every ordinary mistake is an exit 2 with a
one-line message naming what was wrong, found before any work starts, and nothing is written.

Process hygiene and clean failure of terrain / simulate: test_faults_processes.py; corrupt
weights, shards and tiles: test_faults_integrity.py.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from mtrmap.cli import main
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.io import load_elevation, save_elevation


def run(argv: list[str], capsys) -> tuple[int, str]:
    """(exit code, stderr) of ``mtrmap ARGV`` in this process; argparse's exit counts too.
    An exception other than the CLI's own errors propagates and fails the test: a traceback."""
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    return code, capsys.readouterr().err


def assert_refused(code: int, err: str, *needles: str) -> None:
    """Exit 2, and the last stderr line (argparse prints usage first) names every needle."""
    assert code == 2, err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert "error:" in line
    for needle in needles:
        assert needle in line, line


@pytest.fixture
def flat_map(tmp_path) -> Path:
    heights = np.zeros((60, 60), np.float32)
    heights[:, 30:] = 0.1
    path = tmp_path / "flat.npz"
    save_elevation(ElevationMap.from_array(heights, 0.04), path)
    return path


@pytest.fixture
def a_file(tmp_path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    return path


# --- configs -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, needles",
    [
        ('train:\n  epochs: "80"\n', ["train.epochs must be int", "'80'"]),
        ('train:\n  epochs: "eighty"\n', ["train.epochs must be int", "'eighty'"]),
        ("train:\n  epochs: 0\n", ["TrainConfig.epochs must be in [1, inf)", "got 0"]),
        ("train:\n  lr: -0.1\n", ["TrainConfig.lr must be in (0, inf)"]),
        ("train: [1, 2\n  epochs: 3\n", ["not valid YAML", "line 2"]),
        ("- 1\n- 2\n", ["must hold a mapping of fields"]),
    ],
)
def test_a_bad_training_config_is_refused_before_any_folder_is_made(
    tmp_path, capsys, text, needles
):
    config = tmp_path / "c.yaml"
    config.write_text(text)
    out = tmp_path / "run"
    argv = ["train-teacher", "--data", str(tmp_path), "--out", str(out), "--config", str(config)]
    assert_refused(*run(argv, capsys), *needles)
    assert not out.exists()


def test_a_tile_config_value_of_the_wrong_type_names_the_field(tmp_path, capsys):
    config = tmp_path / "tile.yaml"
    config.write_text('size_m: "six"\n')
    out = tmp_path / "T"
    argv = ["terrain", "--out", str(out), "--count", "1", "--config", str(config)]
    assert_refused(*run(argv, capsys), "size_m must be float", "'six'")
    assert not out.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["terrain", "--out", "{tmp}/T", "--count", "1"],
        ["simulate", "--terrains", "{tmp}", "--out", "{tmp}/D"],
        ["train-teacher", "--data", "{tmp}", "--out", "{tmp}/R"],
        ["distill", "--data", "{tmp}", "--teacher", "{tmp}", "--out", "{tmp}/R"],
        ["pipeline", "--out", "{tmp}/P"],
    ],
    ids=lambda a: a[0],
)
def test_a_missing_config_file_is_named(tmp_path, capsys, argv):
    argv = [a.format(tmp=tmp_path) for a in argv] + ["--config", str(tmp_path / "nope.yaml")]
    assert_refused(*run(argv, capsys), "nope.yaml does not exist")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_run_folder_is_made_only_once_its_data_can_be_read(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train-teacher", "--data", str(tmp_path / "none"), "--out", str(out)]
    assert_refused(*run(argv, capsys), "is not a finished mtrmap dataset")
    assert not out.exists()  # no teacher_config.yaml left to describe a run that never started


# --- option values -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["map", "{map}", "--out", "{tmp}/o.npz", "--fill-holes", "-5"], ["--fill-holes", ">= 0"]),
        (["map", "{map}", "--out", "{tmp}/o.npz", "--resample", "0"], ["--resample", "> 0"]),
        (["map", "{map}", "--out", "{tmp}/o.npz", "--resample", "nan"], ["--resample", "> 0"]),
        (["map", "{map}", "--out", "{tmp}/o.npz", "--threads", "-1"], ["--threads", ">= 0"]),
        (["map", "{map}", "--out", "{tmp}/o.npz", "--index", "-1"], ["--index", ">= 0"]),
        (["map", "{map}", "--out", "{tmp}/o.npz", "--height-scale", "0"], ["--height-scale"]),
        (["terrain", "--out", "{tmp}/T", "--resolution", "0"], ["--resolution", "> 0"]),
        (["terrain", "--out", "{tmp}/T", "--size-m", "-6"], ["--size-m", "> 0"]),
        (["terrain", "--out", "{tmp}/T", "--workers", "-2"], ["--workers", ">= 0"]),
        (["terrain", "--out", "{tmp}/T", "--count", "0"], ["--count", ">= 1"]),
        (["terrain", "--out", "{tmp}/T", "--seed", "x"], ["--seed", "not an integer"]),
        (["simulate", "--terrains", "{tmp}", "--out", "{tmp}/D", "--workers", "-1"], ["--workers"]),
        (["simulate", "--terrains", "{tmp}", "--out", "{tmp}/D", "--samples", "0"], ["--samples"]),
        (["train-teacher", "--data", "{tmp}", "--out", "{tmp}/R", "--epochs", "0"], ["--epochs"]),
        (["train-teacher", "--data", "{tmp}", "--out", "{tmp}/R", "--lr", "-1"], ["--lr", "> 0"]),
        (["bench", "--repeats", "0"], ["--repeats", ">= 1"]),
        (["bench", "--sides", "inf"], ["--sides", "> 0"]),
    ],
    ids=lambda a: " ".join(a[:1] + a[-2:]) if isinstance(a, list) and len(a) > 2 else None,
)
def test_an_option_out_of_range_is_refused_with_its_range(
    tmp_path, flat_map, capsys, argv, needles
):
    argv = [a.format(tmp=tmp_path, map=flat_map) for a in argv]
    before = sorted(tmp_path.iterdir())
    assert_refused(*run(argv, capsys), *needles)
    assert sorted(tmp_path.iterdir()) == before


@pytest.mark.parametrize(
    "device, needle", [("banana", "is not a device"), ("cuda:7", "cuda"), ("tpu", "not a device")]
)
def test_a_device_this_machine_lacks_is_refused_before_work(
    tmp_path, flat_map, capsys, device, needle
):
    out = tmp_path / "o.npz"
    argv = ["map", str(flat_map), "--out", str(out), "--device", device]
    assert_refused(*run(argv, capsys), "--device", needle)
    assert not out.exists()


def test_cuda_on_a_cpu_only_build_says_so(tmp_path, flat_map, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    argv = ["evaluate", "--model", "default", "--data", str(tmp_path), "--device", "cuda"]
    assert_refused(*run(argv, capsys), "--device cuda", "use --device cpu")


# --- outputs: refused before the work, nothing half-written ---------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["map", "{map}", "--out", "{out}"],
        ["map", "{map}", "--out", "{tmp}/ok.npz", "--png", "{out}"],
        ["plot", "{map}", "-o", "{out}"],
        ["terrain", "--out", "{out}", "--count", "1", "--size-m", "3"],
        ["simulate", "--terrains", "{tmp}", "--out", "{out}", "--samples", "2"],
        ["evaluate", "--model", "default", "--data", "{tmp}", "--json", "{out}"],
        ["bench", "--json", "{out}"],
        ["export", "--out", "{out}"],
    ],
    ids=lambda a: " ".join(a[:1] + [a[a.index("{out}") - 1]]),
)
@pytest.mark.parametrize("where", ["parent_is_a_file", "proc"])
def test_an_output_that_cannot_be_written_is_refused_first(
    tmp_path, flat_map, a_file, capsys, argv, where
):
    out = a_file / "x.out" if where == "parent_is_a_file" else Path("/proc/mtrmap_x.out")
    if where == "proc" and not Path("/proc/self").is_dir():
        pytest.skip("no /proc here")
    argv = [a.format(tmp=tmp_path, map=flat_map, out=out) for a in argv]
    before = sorted(tmp_path.iterdir())
    assert_refused(*run(argv, capsys), "cannot write", str(out))
    assert sorted(tmp_path.iterdir()) == before  # ok.npz (map --png) was not written either


def test_an_output_folder_that_is_a_file_is_refused(tmp_path, a_file, capsys):
    assert_refused(*run(["terrain", "--out", str(a_file), "--count", "1"], capsys), "is a file")
    assert a_file.read_text() == "not a folder"


def test_a_folder_that_takes_no_new_files_is_refused(tmp_path, flat_map, capsys, monkeypatch):
    """As for a read-only folder (root writes into those, so the refusal is simulated here;
    the next test makes a real one where the tests do not run as root)."""
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    out = tmp_path / "ro" / "o.npz"
    assert_refused(*run(["map", str(flat_map), "--out", str(out)], capsys), "Permission denied")


@pytest.mark.skipif(
    os.name != "posix" or os.geteuid() != 0 or not shutil.which("setpriv"),
    reason="needs root and setpriv to run a command as another user",
)
def test_a_read_only_folder_is_refused_for_another_user(flat_map):
    """Where the tests run as root (CI), a real read-only folder, tried as user nobody."""
    base = Path(tempfile.mkdtemp(prefix="mtrmap-ro-"))  # not under tmp_path: nobody must enter
    try:
        base.chmod(0o777)
        shutil.copy(flat_map, base / "flat.npz")
        ro = base / "ro"
        ro.mkdir(mode=0o555)
        ro.chmod(0o555)
        mtrmap = Path(sys.executable).with_name("mtrmap")
        nobody = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", str(mtrmap)]
        env = {**os.environ, "HOME": str(base), "MTRMAP_CACHE_DIR": str(base / "cache")}
        # the environment may sit where user nobody cannot read it (a clone in /root)
        can_run = subprocess.run(
            nobody[:-1] + [sys.executable, "-c", "import mtrmap"], cwd=base, env=env,
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        if can_run.returncode != 0:
            pytest.skip(f"user nobody cannot run this environment's Python ({sys.executable}): "
                        f"{can_run.stderr.strip().splitlines()[-1:]}")  # fmt: skip
        for argv in (
            ["map", "flat.npz", "--out", "ro/o.npz"],
            ["terrain", "--out", "ro/T", "--count", "1", "--size-m", "3"],
        ):
            result = subprocess.run(
                nobody + argv, cwd=base, env=env, capture_output=True, text=True, timeout=120
            )
            assert result.returncode == 2, result.stderr
            assert "Traceback" not in result.stderr and "does not take new files" in result.stderr
        assert list(ro.iterdir()) == []
    finally:
        shutil.rmtree(base, ignore_errors=True)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes anywhere")
def test_a_read_only_folder_is_refused(tmp_path, flat_map, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        for argv in (
            ["map", str(flat_map), "--out", str(ro / "o.npz")],
            ["terrain", "--out", str(ro / "T"), "--count", "1"],
        ):
            assert_refused(*run(argv, capsys), "cannot write")
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


# --- heights -------------------------------------------------------------------------------


def test_integer_heights_need_their_unit(tmp_path, capsys):
    centimetres = np.full((60, 60), 10, np.int32)
    centimetres[:, 30:] = 25
    np.save(tmp_path / "cm.npy", centimetres)
    argv = [
        "map",
        str(tmp_path / "cm.npy"),
        "--resolution",
        "0.04",
        "--out",
        str(tmp_path / "o.npz"),
    ]
    assert_refused(*run(argv, capsys), "integers", "--height-scale")
    assert not (tmp_path / "o.npz").exists()
    emap = load_elevation(tmp_path / "cm.npy", resolution=0.04, height_scale=0.01)
    np.testing.assert_allclose(emap.heights, centimetres * 0.01, rtol=1e-6)
    assert run([*argv, "--height-scale", "0.01"], capsys)[0] == 0


def test_integer_geotiff_heights_need_their_unit(tmp_path):
    import tifffile

    path = tmp_path / "dem_mm.tif"
    tifffile.imwrite(path, np.full((50, 50), 1500, np.int16))
    with pytest.raises(MtrmapError, match="integers"):
        load_elevation(path, resolution=1.0)
    emap = load_elevation(path, resolution=1.0, height_scale=0.001)
    assert np.allclose(emap.heights, 1.5)


def test_a_height_scale_for_a_format_that_stores_metres_is_refused(tmp_path):
    path = tmp_path / "m.png"
    save_elevation(ElevationMap.from_array(np.zeros((50, 50)), 0.04), path, height_range=(0, 1))
    with pytest.raises(MtrmapError, match="height_scale"):
        load_elevation(path, resolution=0.04, height_range=(0, 1), height_scale=0.01)


@pytest.mark.parametrize(
    "values, needle",
    [
        (np.zeros((50, 50), complex), "real floating-point"),
        (np.zeros((50, 50), bool), "real floating-point"),
        (np.full((50, 50), 1e29), "beyond +-10000 m"),
        (np.full((50, 50), -2e4), "beyond +-10000 m"),
    ],
    ids=["complex", "bool", "1e29", "-20 km"],
)
def test_heights_that_cannot_be_metres_are_refused(tmp_path, capsys, values, needle):
    np.save(tmp_path / "h.npy", values)
    argv = [
        "map",
        str(tmp_path / "h.npy"),
        "--resolution",
        "0.04",
        "--out",
        str(tmp_path / "o.npz"),
    ]
    assert_refused(*run(argv, capsys), "h.npy", needle)
    assert not (tmp_path / "o.npz").exists()


def test_infinite_heights_are_unknown_and_counted(tmp_path, capsys):
    heights = np.zeros((60, 60))
    heights[:3] = np.inf
    heights[3, :5] = -np.inf
    heights[4, :2] = np.nan
    emap = ElevationMap.from_array(heights, 0.04)
    assert np.isnan(emap.heights[:4]).sum() == 185 and emap.infinite_cells == 185
    assert "(185 of them +-inf)" in emap.describe() and "inf m" not in emap.describe()
    np.save(tmp_path / "h.npy", heights)
    code, _ = run(
        ["map", str(tmp_path / "h.npy"), "--resolution", "0.04", "--out", str(tmp_path / "o.npz")],
        capsys,
    )
    assert code == 0


# --- memory --------------------------------------------------------------------------------


def test_a_map_too_large_for_the_memory_left_is_refused_before_allocating(
    tmp_path, flat_map, capsys, monkeypatch
):
    import mtrmap.mapping.mtrmapper as mtrmapper

    monkeypatch.setattr(mtrmapper, "available_memory_bytes", lambda: 100 * 2**20)
    out = tmp_path / "o.npz"
    assert_refused(*run(["map", str(flat_map), "--out", str(out)], capsys), "of memory and", "crop")
    assert not out.exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ulimit -v is Linux's")
def test_a_6000_cell_map_under_a_memory_limit_is_a_message_not_a_crash(tmp_path):
    heights = np.zeros((6000, 6000), np.float32)
    heights[:, 3000:] = 0.2
    save_elevation(ElevationMap.from_array(heights, 0.04), tmp_path / "big.npz")
    mtrmap = Path(sys.executable).with_name("mtrmap")
    command = (
        f"ulimit -v 3000000; exec {mtrmap} map {tmp_path / 'big.npz'} --out {tmp_path / 'o.npz'}"
    )
    result = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "of memory and" in result.stderr
    assert not (tmp_path / "o.npz").exists()


def test_a_large_map_is_mapped_in_blocks_with_the_same_result(monkeypatch, rng):
    import mtrmap.mapping.mtrmapper as mtrmapper

    heights = (rng.normal(size=(170, 150)) * 0.05).astype(np.float32)
    heights[60:75, 40:48] = np.nan
    emap = ElevationMap.from_array(heights, 0.04)
    mapper = mtrmapper.MTrMapper.from_pretrained(backend="torch", precision="fp32")
    whole = mapper(emap).trav
    monkeypatch.setattr(mtrmapper, "BLOCK_CELLS", 31)  # 5 x 4 blocks, uneven at the ends
    blocks = mapper(emap).trav
    assert np.array_equal(np.isnan(whole), np.isnan(blocks))
    np.testing.assert_allclose(blocks, whole, atol=1e-5, equal_nan=True)


# --- caches --------------------------------------------------------------------------------


def test_a_damaged_soft_label_chunk_is_computed_again(tmp_path):
    from mtrmap.train.distill import _cached_chunk

    shape = (4, 8, 3, 3)
    good = np.full(shape, 0.25, np.float32)
    good[0, 0, 0, 0] = np.nan  # the teacher's patch left the tile: a valid value
    np.save(tmp_path / "good.npy", good)
    np.testing.assert_array_equal(_cached_chunk(tmp_path / "good.npy", shape), good)
    assert _cached_chunk(tmp_path / "missing.npy", shape) is None
    (tmp_path / "garbage.npy").write_bytes(b"\x93NUMPY garbage")
    truncated = (tmp_path / "good.npy").read_bytes()[:-40]
    (tmp_path / "truncated.npy").write_bytes(truncated)
    np.save(tmp_path / "shape.npy", good[:2])
    np.save(tmp_path / "range.npy", good * 8)
    for name in ("garbage", "truncated", "shape", "range"):
        assert _cached_chunk(tmp_path / f"{name}.npy", shape) is None, name


@pytest.mark.parametrize(
    "overrides, needle",
    [
        ({"stairs": {"riser_m": [0.3, 0.1]}}, "stairs.riser_m must be a range (lo, hi)"),
        ({"stairs": {"up_down_probability": 1.5}}, "must be in [0, 1]"),
        ({"ramp": {"slope_deg": [5, float("inf")]}}, "must be finite"),
        ({"stairs": {"steps": "many"}}, "stairs.steps must be"),
    ],
)
def test_a_bad_generator_override_is_refused_before_any_tile(tmp_path, capsys, overrides, needle):
    import yaml

    config = tmp_path / "tile.yaml"
    config.write_text(yaml.safe_dump({"generator_overrides": overrides}))
    out = tmp_path / "T"
    argv = ["terrain", "--out", str(out), "--count", "1", "--size-m", "3", "--config", str(config)]
    assert_refused(*run(argv, capsys), needle)
    assert not out.exists()


def test_tile_config_ranges_name_the_field():
    from mtrmap.terrain.tile import TileConfig

    with pytest.raises(MtrmapError, match=r"TileConfig.blend_m must be in \[0, inf\), got -1"):
        TileConfig(blend_m=-1.0)
