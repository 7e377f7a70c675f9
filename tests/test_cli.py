import subprocess
import sys

import numpy as np
import pytest

from conftest import REAL_FILES
from mtrmap.cli import main
from mtrmap.grid import MTrMap


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mtrmap.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_demo_writes_figure_and_summary(tmp_path):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "elevation.png").stat().st_size > 10_000
    summary = (tmp_path / "summary.txt").read_text()
    for feature in ("steep_slope", "narrow_path", "large_step", "rough_ground"):
        assert feature in summary
    assert summary.count("simulation: traversable toward") == 4
    model, simulated = _verdicts(summary)
    agree = sum(8 - len(m ^ s) for m, s in zip(model, simulated, strict=True))
    assert f"model and simulation agree on {agree} of 32 feature headings" in summary
    # the shipped model must clearly beat the best constant answer ("everywhere" or "nowhere",
    # 20 of 32 on this scene: the simulation finds 12 headings traversable)
    traversable = sum(len(s) for s in simulated)
    assert max(traversable, 32 - traversable) < 26 <= agree, summary


def _verdicts(summary: str) -> tuple[list[set[str]], list[set[str]]]:
    """Per feature, the headings the summary calls traversable: the model's, the simulation's."""
    model, simulated = [], []
    for line in summary.splitlines():
        if "traversable toward " not in line:
            continue
        yes = line.split("traversable toward ")[1].split("; not toward")[0]
        headings = set() if yes == "no heading" else set(yes.split(", "))
        (simulated if line.strip().startswith("simulation:") else model).append(headings)
    assert len(model) == len(simulated) == 4, summary
    return model, simulated


def test_demo_simulation_check_sees_the_showcase_physics():
    from mtrmap.robot import RobotSpec
    from mtrmap.terrain.showcase import showcase_scene
    from mtrmap.workflows.demo import simulated_verdict

    emap, features = showcase_scene()
    by_name = {f.name: f for f in features}
    path = simulated_verdict(emap, by_name["narrow_path"], RobotSpec())
    assert path.tolist() == [True, False, False, False, True, False, False, False]  # along x only
    slope = simulated_verdict(emap, by_name["steep_slope"], RobotSpec())
    assert not slope[2] and slope[6]  # 32 deg: not up (north), down (south)


def test_terrain_command_same_seed_same_bytes(tmp_path):
    args = ["terrain", "--count", "2", "--seed", "5", "--size-m", "3", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    for name in ("tile_00000.npz", "tile_00001.npz"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_terrain_kind_weights_flag(tmp_path, capsys):
    import json

    from mtrmap.terrain.tile import load_tile

    args = ["terrain", "--count", "1", "--size-m", "3", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "a"), "--kind-weights", "step=1,flat=0"]) == 0
    saved = json.loads((tmp_path / "a" / "terrain_config.json").read_text())
    assert saved["tile"]["kind_weights"] == {"step": 1.0, "flat": 0.0}
    assert load_tile(tmp_path / "a" / "tile_00000.npz").config.kind_weights["step"] == 1.0
    assert main([*args, "--out", str(tmp_path / "b"), "--kind-weights", "step:2"]) != 0
    assert "NAME=NUMBER" in capsys.readouterr().err
    assert not (tmp_path / "b").exists() or not list((tmp_path / "b").glob("*.npz"))


def real_args(opts: dict) -> list[str]:
    args = []
    if "resolution" in opts:
        args += ["--resolution", str(opts["resolution"])]
    if "height_range" in opts:
        args += ["--height-range", *map(str, opts["height_range"])]
    if "png_layout" in opts:
        args += ["--png-layout", opts["png_layout"]]
    return args


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_plot_draws_every_real_file(real_data, tmp_path, name):
    out = tmp_path / "fig.png"
    assert main(["plot", str(real_data / name), "-o", str(out), *real_args(REAL_FILES[name])]) == 0
    assert out.stat().st_size > 5_000


def test_plot_draws_an_mtrmap(tmp_path, rng):
    trav = rng.uniform(size=(8, 40, 50)).astype(np.float32)
    trav[:, :5] = np.nan
    mtr = MTrMap(resolution=0.04, trav=trav)
    np.savez(tmp_path / "m.npz", trav=mtr.trav, resolution=0.04, origin=mtr.origin)
    assert main(["plot", str(tmp_path / "m.npz"), "-o", str(tmp_path / "m.png")]) == 0
    assert (tmp_path / "m.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, message",
    [
        (["plot", "missing.npz"], "does not exist"),
        (["plot", "{tmp}/map.xyz"], "unknown elevation-map format"),
        (["plot", "{tmp}/nan.npz"], "no known heights"),
        (["plot", "{tmp}/flat.png"], "resolution"),
        (
            ["terrain", "--out", "{tmp}/t", "--kinds", "lava", "--count", "1"],
            "unknown terrain kind",
        ),
    ],
)
def test_bad_input_one_line_error_nonzero_exit_nothing_written(tmp_path, args, message):
    (tmp_path / "map.xyz").write_text("x")
    np.savez(tmp_path / "nan.npz", heights=np.full((3, 3), np.nan), resolution=0.04)
    from PIL import Image

    Image.fromarray(np.full((4, 4), 9, np.uint8)).save(tmp_path / "flat.png")
    before = set(tmp_path.rglob("*"))
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    result = (
        run_cli(*args, "-o", str(tmp_path / "out.png")) if args[0] == "plot" else run_cli(*args)
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr
    assert set(tmp_path.rglob("*")) == before


# What each command reads and writes, in the words its --help must use for them.
COMMAND_IO = {
    "demo": ("shipped model", "--out"),
    "robot": ("urdf", "--out", "--png"),
    "map": ("elevation", "--out"),
    "export": ("--model", "--out"),
    "plot": ("file", "--output"),
    "plan": ("elevation", "--out"),
    "drive": ("elevation", "--out"),
    "navigate": ("terrain", "--out"),
    "behaviour": ("--model", "--json"),
    "scan": ("terrain", "--out"),
    "terrain": ("--count", "--out"),
    "simulate": ("--terrains", "--out"),
    "info": ("dataset", "prints"),
    "train-teacher": ("--data", "--out"),
    "distill": ("--data", "--out"),
    "evaluate": ("--data", "--json"),
    "encoding-stats": ("--data", "prints"),
    "bench": ("--model", "--json"),
    "pipeline": ("--preset", "--out"),
    "ship": ("--run", "--to"),
    "ros2": ("gridmap", "mtrmap navigate"),
}


def test_help_explains_every_command():
    """Every command's --help says what it does (a description), names what it reads and what
    it writes, and explains every option."""
    import argparse

    from mtrmap.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(COMMAND_IO)  # a new command gets its line here
    for name, command in sub.choices.items():
        assert command.description and len(command.description) > 60, name
        bare = [a.dest for a in command._actions if not a.help and a.dest != "help"]
        assert not bare, (name, bare)
        text = run_cli(name, "--help").stdout.lower()
        for word in COMMAND_IO[name]:
            assert word.lower() in text, (name, word)
        nodes = [a for a in command._actions if isinstance(a, argparse._SubParsersAction)]
        for node_name, node in (nodes[0].choices.items() if nodes else ()):  # mtrmap ros2 NODE
            assert node.description and len(node.description) > 60, node_name
            bare = [a.dest for a in node._actions if not a.help and a.dest != "help"]
            assert not bare, (name, node_name, bare)
