"""The runtime install for robot computers (``pip install mtrmap``: no PyTorch, no MuJoCo).

A small virtual environment gets the package as a user would install it (a wheel built from
this tree, the runtime dependencies only). In it ``mtrmap map`` must give the full install's
MTrMap within 1e-4 in probability, with the shipped ONNX model, and every command that needs an
extra must say which one. ``pytest -m slow`` repeats the map check on the other Python versions
this machine has (3.10, ROS 2 Humble's; 3.12, Jazzy's).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mtrmap.grid import ElevationMap
from mtrmap.io import save_elevation
from mtrmap.mapping.mtrmapper import MTrMapper

REPO = Path(__file__).resolve().parents[1]
PYENV = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
MAX_VENV_BYTES = 500e6  # issue 13: the whole runtime environment


def make_runtime(python: str, folder: Path) -> Path:
    """A venv at ``folder`` for interpreter ``python`` with ``pip install REPO`` (no extras)
    done by this environment's pip; returns its bin/ folder. No pip inside, no .pyc files:
    a few seconds and ~80 MB less than a plain ``python -m venv`` + ``pip install``."""
    subprocess.run([python, "-m", "venv", "--without-pip", str(folder)], check=True)
    pip = [sys.executable, "-m", "pip", "--python", str(folder / "bin" / "python")]
    result = subprocess.run(
        [*pip, "install", "-q", "--no-compile", str(REPO)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return folder / "bin"


@pytest.fixture(scope="module")
def runtime(tmp_path_factory) -> Path:
    return make_runtime(sys.executable, tmp_path_factory.mktemp("runtime_venv"))


@pytest.fixture(scope="module")
def terrain(tmp_path_factory) -> Path:
    """A 7.2 x 6 m map with a step, a ramp, rough ground and a hole (unknown cells)."""
    rng = np.random.default_rng(7)
    rows, cols = 150, 180
    y, x = np.mgrid[0:rows, 0:cols] * 0.04
    heights = 0.02 * rng.standard_normal((rows, cols)) + np.where(x > 3.0, 0.25, 0.0)
    heights += np.clip((y - 3.0) * 0.4, 0, 0.6)
    heights[60:70, 40:52] = np.nan
    path = tmp_path_factory.mktemp("runtime_map") / "terrain.npz"
    save_elevation(ElevationMap.from_array(heights.astype(np.float32), 0.04), path)
    return path


def mtrmap(bin_dir: Path, *args: str, cwd: Path, timeout: int = 300):
    env = {
        "PATH": f"{bin_dir}:/usr/bin:/bin",
        "HOME": str(cwd),
        "MTRMAP_CACHE_DIR": str(cwd / "cache"),  # no export made by the full install to lean on
        "MPLBACKEND": "Agg",
    }
    return subprocess.run(
        [str(bin_dir / "mtrmap"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def assert_same_as_full_install(bin_dir: Path, terrain: Path, cwd: Path) -> None:
    result = mtrmap(bin_dir, "map", str(terrain), "--out", "m.npz", cwd=cwd)
    assert result.returncode == 0, result.stderr
    with np.load(cwd / "m.npz") as data:
        runtime_trav = data["trav"]
    emap = ElevationMap.from_array(np.load(terrain)["heights"], 0.04)
    full = MTrMapper.from_pretrained(backend="torch", precision="fp32")(emap).trav
    assert np.array_equal(np.isnan(runtime_trav), np.isnan(full))
    assert np.isfinite(full).mean() > 0.3  # the comparison covers most of the map
    assert np.nanmax(np.abs(runtime_trav - full)) < 1e-4


def test_the_runtime_maps_like_the_full_install(runtime, terrain, tmp_path):
    assert_same_as_full_install(runtime, terrain, tmp_path)
    assert not (tmp_path / "cache" / "onnx").exists()  # the shipped ONNX file, not an export


def test_the_runtime_has_no_torch_and_no_mujoco(runtime, tmp_path):
    for module in ("torch", "mujoco", "pyarrow", "safetensors"):
        result = subprocess.run(
            [str(runtime / "python"), "-c", f"import {module}"], capture_output=True, text=True
        )
        assert result.returncode != 0 and "ModuleNotFoundError" in result.stderr, module


def test_the_public_api_imports_in_the_runtime_and_maps_a_map(runtime, terrain, tmp_path):
    """``from mtrmap import ...`` (docs/api.md) works without PyTorch and MuJoCo, and the
    names do what the README's three lines say: load a map, map it, plan on it."""
    script = f"""
import sys
from mtrmap import (DirectionalCostmap, ElevationMap, MTrMap, MTrMapper, MtrmapError,
                    PlannerConfig, RollingMTrMapper, load_elevation, plan_path, save_elevation)
emap = load_elevation({str(terrain)!r})
mtr = MTrMapper.from_pretrained()(emap)
assert isinstance(mtr, MTrMap) and mtr.trav.shape == (8, *emap.shape)
save_elevation(emap, {str(tmp_path / "copy.npz")!r})
assert "torch" not in sys.modules and "mujoco" not in sys.modules
print("ok")
"""
    result = subprocess.run(
        [str(runtime / "python"), "-c", script],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={"HOME": str(tmp_path), "MTRMAP_CACHE_DIR": str(tmp_path / "cache")},
    )
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-3000:]


def test_the_runtime_environment_is_small(runtime):
    venv = runtime.parent
    size = sum(p.stat().st_size for p in venv.rglob("*") if p.is_file() and not p.is_symlink())
    assert size < MAX_VENV_BYTES, f"{size / 1e6:.0f} MB"


@pytest.mark.parametrize(
    "args, extra",
    [
        (["simulate", "--terrains", "{tmp}", "--out", "{tmp}/D"], "mtrmap[sim]"),
        (["info", "{tmp}"], "mtrmap[sim]"),
        (["train-teacher", "--data", "{tmp}", "--out", "{tmp}/R"], "mtrmap[train]"),
        (["distill", "--data", "{tmp}", "--teacher", "{tmp}", "--out", "{tmp}/R"], "mtrmap[train]"),
        (["pipeline", "--out", "{tmp}/P"], "mtrmap[train]"),
        (["evaluate", "--model", "default", "--data", "{tmp}"], "mtrmap[train]"),
        (["bench"], "mtrmap[train]"),
        (["export", "--out", "{tmp}/s.onnx"], "mtrmap[train]"),
        (["map", "{map}", "--out", "{tmp}/m.npz", "--backend", "torch"], "mtrmap[train]"),
        (["map", "{map}", "--out", "{tmp}/m.npz", "--device", "cuda"], "mtrmap[train]"),
    ],
    ids=lambda a: " ".join(a[:1] + a[-2:]) if isinstance(a, list) else None,
)
def test_a_command_that_needs_an_extra_names_it(runtime, terrain, tmp_path, args, extra):
    args = [a.format(tmp=tmp_path, map=terrain) for a in args]
    result = mtrmap(runtime, *args, cwd=tmp_path, timeout=120)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert f"pip install '{extra}'" in result.stderr.strip().splitlines()[-1]


def test_the_runtime_plots_and_runs_the_demo(runtime, terrain, tmp_path):
    result = mtrmap(runtime, "plot", str(terrain), "-o", "t.png", cwd=tmp_path)
    assert result.returncode == 0 and (tmp_path / "t.png").stat().st_size > 10_000, result.stderr
    result = mtrmap(runtime, "demo", "--out", "demo", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = (tmp_path / "demo" / "summary.txt").read_text()
    assert "narrow_path" in summary and "mtrmap[sim]" in summary


def _interpreters() -> list[str]:
    found = sorted(PYENV.glob("3.1[02].*/bin/python3.1[02]"))
    return [str(p) for p in found] or ["(none)"]


@pytest.mark.slow
@pytest.mark.parametrize("python", _interpreters())
def test_the_runtime_on_other_python_versions(python, terrain, tmp_path):
    if python == "(none)":
        pytest.skip(f"no Python 3.10 / 3.12 under {PYENV}")
    bin_dir = make_runtime(python, tmp_path / "venv")
    assert_same_as_full_install(bin_dir, terrain, tmp_path)


def test_the_code_needs_no_python_newer_than_3_10():
    """Only 3.11 runs the whole suite on these machines: vermin checks the oldest version the
    code needs (ruff's target-version, py310, lints for it too)."""
    vermin = Path(sys.executable).with_name("vermin")
    if not vermin.exists():
        pytest.skip("vermin is not installed (pip install 'mtrmap[dev]')")
    result = subprocess.run(
        [str(vermin), "--no-tips", "--violations", "--eval-annotations", "-t=3.10-", "src"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_runtime_plans(runtime, tmp_path):
    """``mtrmap plan`` belongs to the runtime: the shipped model through ONNX Runtime."""
    rng = np.random.default_rng(3)
    heights = (0.005 * rng.standard_normal((200, 250))).astype(np.float32)
    save_elevation(ElevationMap.from_array(heights, 0.04), tmp_path / "flat.npz")
    result = mtrmap(
        runtime, "plan", "flat.npz", "--start", "2,2,0", "--goal", "8,6,90", "--out", "p.csv",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    rows = (tmp_path / "p.csv").read_text().splitlines()
    assert rows[0] == "x,y,yaw_deg" and len(rows) > 100
