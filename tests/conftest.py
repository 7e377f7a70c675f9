"""Shared fixtures. Real data is read from ../shared/data beside the repository (or the folder
named by MTRMAP_SHARED_DATA); tests that need it skip cleanly where it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("MTRMAP_SHARED_DATA", REPO.parent / "shared" / "data"))
REAL = SHARED_DATA / "real"


def pytest_report_header(config) -> list[str]:
    """The machine and the simulator at the top of every run, so a failure on a new kind of
    machine names it: the CPU and its vector ISA, MuJoCo (against the version constraints.txt
    pins) and numpy."""
    import mujoco
    import numpy as np

    from mtrmap.hardware import machine

    m = machine()
    pinned = next(
        (
            line.split("==")[1].strip()
            for line in (REPO / "constraints.txt").read_text().splitlines()
            if line.startswith("mujoco==")
        ),
        "",
    )
    pin = "the pinned version" if mujoco.__version__ == pinned else f"constraints.txt: {pinned}"
    return [
        f"machine: {m['cpu']}, {m['cores']} cores, ISA {' '.join(m['isa']) or 'below AVX2'}",
        f"simulator: MuJoCo {mujoco.__version__} ({pin}); numpy {np.__version__}",
    ]


@pytest.fixture
def real_data() -> Path:
    if not REAL.is_dir():
        pytest.skip(f"real data not present at {REAL}")
    return REAL


# Every real file with the arguments a user must give for it (documented in the data README).
REAL_FILES = {
    "habtools/horseshoe.rda": {},
    "habtools/horseshoe_1cm.npz": {},
    "habtools/horseshoe_4cm.npz": {},
    "terrain_navigation/hinwil.tif": {},
    "traversability_estimation/elevation_map.bag": {},
    "grid_map/grid_map.bag": {},
    "grid_map/grid_map_bag_ros2": {},
    "grid_map/heightmap_generated.png": dict(
        resolution=0.03, height_range=(-0.3, 0.4), png_layout="grid_map"
    ),
    "elevation_mapping_cupy/elevationMap_8_139cm.png": dict(
        resolution=0.03, height_range=(0, 1.39), png_layout="grid_map"
    ),
    "elevation_mapping_cupy/elevationMap_9_308cm.png": dict(
        resolution=0.03, height_range=(0, 3.08), png_layout="grid_map"
    ),
    "elevation_mapping_cupy/elevationMap_10_277cm.png": dict(
        resolution=0.03, height_range=(0, 2.77), png_layout="grid_map"
    ),
    "elevation_mapping_cupy/elevationMap_11_278cm.png": dict(
        resolution=0.03, height_range=(0, 2.78), png_layout="grid_map"
    ),
    "elevation_mapping_cupy/realStairs_125cm.png": dict(
        resolution=0.04, height_range=(0, 1.25), png_layout="grid_map"
    ),
    "elevation_mapping_cupy/stepping_stones_65cm.png": dict(
        resolution=0.04, height_range=(0, 0.65), png_layout="grid_map"
    ),
    "elevation_mapping_cupy/elevationMap_0_107cm.png": dict(
        resolution=0.04, height_range=(0, 1.07), png_layout="grid_map"
    ),
}


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(12345)


@pytest.fixture(autouse=True, scope="session")
def user_cache(tmp_path_factory):
    """Caches (baseline fits, the mapping backend's choice) go to a temporary folder during
    tests, never into the user's ~/.cache/mtrmap."""
    patch = pytest.MonkeyPatch()
    patch.setenv("MTRMAP_CACHE_DIR", str(tmp_path_factory.mktemp("user_cache")))
    yield
    patch.undo()


@pytest.fixture
def cache_dir(tmp_path, monkeypatch) -> Path:
    """A user cache folder of this test's own (for tests that count what a cache holds)."""
    monkeypatch.setenv("MTRMAP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def write_clean_student(path: Path, like: Path) -> Path:
    """A clean-map student checkpoint at ``path`` (no unknown-mask input: the strict
    receptive-field rule) with ``like``'s architecture, robot, teacher hash and baseline, and seeded
    random weights: coverage and the unknown policy do not depend on the weights."""
    import json

    import torch

    from mtrmap.config import from_dict, to_dict
    from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig
    from mtrmap.train.checkpoint import save_checkpoint

    meta = json.loads((Path(like) / "checkpoint.json").read_text())
    cfg = from_dict(MultiTCNNConfig, {**meta["model"], "mask_input": False}, where="test")
    torch.manual_seed(0)
    names = ("kind", "resolution", "robot", "teacher_sha256", "geometric_baseline")
    keep = {k: meta[k] for k in names if k in meta}
    save_checkpoint(path, MultiTCNN(cfg), {**keep, "model": to_dict(cfg)})
    return path
