"""Batch simulation: deterministic, worker-independent, resumable after a kill, clear errors."""

import dataclasses
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mtrmap.cli import main
from mtrmap.data import Dataset
from mtrmap.data.dataset import sha256_file
from mtrmap.errors import MtrmapError
from mtrmap.labels import LabelThresholds, label_arrays
from mtrmap.robot import RobotSpec
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.poses import read_poses
from mtrmap.sim.rollout import Rollout
from mtrmap.sim.sampling import PlanConfig, assign_splits
from mtrmap.sim.shard import plan_record
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig

SMALL = TileConfig(size_m=5.0)


@pytest.fixture(scope="module")
def tiles(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiles")
    write_tiles(out, SMALL, 4, seed=3, workers=1)
    return out


def config(samples=96, **plan):
    return SimulateConfig(
        plan=PlanConfig(samples=samples, shard_size=16, edge_margin_m=1.2, **plan)
    )


def shard_digests(root):
    manifest = json.loads((root / "manifest.json").read_text())
    return [(s["file"], s["sha256"]) for s in manifest["shards"]]


def test_same_seed_same_dataset_for_any_worker_count(tiles, tmp_path):
    a = simulate_dataset(tiles, tmp_path / "a", config(), workers=1)
    b = simulate_dataset(tiles, tmp_path / "b", config(), workers=2)
    assert shard_digests(a) == shard_digests(b)
    c = simulate_dataset(
        tiles, tmp_path / "c", SimulateConfig(plan=config().plan, seed=1), workers=2
    )
    assert shard_digests(a) != shard_digests(c)


def test_splits_are_by_tile_and_held_out_tiles_use_bin_headings(tiles, tmp_path):
    ds = Dataset(simulate_dataset(tiles, tmp_path / "d", config(), workers=2))
    by_tile = {}
    s = ds.samples()
    for tile, split in zip(s["tile_index"], s["split"], strict=True):
        by_tile.setdefault(int(tile), set()).add(split)
    assert all(len(v) == 1 for v in by_tile.values())
    assert {"train", "val", "test"} == set().union(*by_tile.values())
    test = ds.samples("test")
    np.testing.assert_allclose(test["heading_rad"], test["direction"] * np.pi / 4)
    assert len(test["label"]) % 8 == 0
    train = ds.samples("train")
    assert len(np.unique(np.round(train["heading_rad"], 6))) == len(train["heading_rad"])
    emap, _, _ = ds.tile(int(test["tile_index"][0]))
    x, y = emap.cell_to_world(test["row"], test["col"])
    np.testing.assert_allclose(test["x"], x)
    np.testing.assert_allclose(test["y"], y)
    ds.verify()


def test_labels_can_be_rederived_from_raw_outcomes(tiles, tmp_path):
    ds = Dataset(simulate_dataset(tiles, tmp_path / "e", config(), workers=2))
    s = ds.samples()
    np.testing.assert_array_equal(label_arrays(s), s["label"])
    strict = label_arrays(s, LabelThresholds(roll_deg=5, pitch_deg=5))
    assert (strict <= s["label"]).all() and (strict < s["label"]).any()


def test_force_split_puts_every_tile_in_one_split(tiles, tmp_path):
    ds = Dataset(simulate_dataset(tiles, tmp_path / "f", config(64, force_split="test")))
    assert set(ds.samples()["split"]) == {"test"}


def test_only_splits_simulates_those_shards_and_a_full_rerun_adds_the_rest(tiles, tmp_path):
    full = simulate_dataset(tiles, tmp_path / "full", config(), workers=1)
    part = simulate_dataset(tiles, tmp_path / "part", config(), workers=1, only_splits=("test",))
    whole, some = (json.loads((d / "manifest.json").read_text()) for d in (full, part))
    assert some["tiles"] == whole["tiles"]  # every tile, with its split, listed
    assert {s["split"] for s in some["shards"]} == {"test"}
    assert some["shards"] == [s for s in whole["shards"] if s["split"] == "test"]
    assert "train" in Dataset(part).unsimulated_splits
    with pytest.raises(MtrmapError, match="lists train tiles but holds no samples of them"):
        Dataset(part).samples("train")
    from mtrmap.evaluation.evaluate import load_split

    with pytest.raises(MtrmapError, match="listed but not simulated: train, val"):
        load_split(Dataset(part), "train")
    val = simulate_dataset(tiles, tmp_path / "part", config(), workers=1, only_splits=("val",))
    assert {s["split"] for s in json.loads((val / "manifest.json").read_text())["shards"]} == {
        "val",
        "test",
    }  # the test shards an earlier run made stay listed
    assert len(Dataset(part).samples("test")) == len(Dataset(full).samples("test")) > 0
    simulate_dataset(tiles, part, config(), workers=1)  # the rest, same plan
    assert shard_digests(part) == shard_digests(full)
    again = simulate_dataset(tiles, full, config(), workers=1, only_splits=("test",))
    assert shard_digests(again) == shard_digests(part)  # a complete dataset keeps every shard
    one = simulate_dataset(tiles, tmp_path / "one", config(force_split="val"), workers=1)
    with pytest.raises(MtrmapError, match="puts no tile in 'test'"):
        simulate_dataset(tiles, one, config(force_split="val"), workers=1, only_splits=("test",))
    with pytest.raises(MtrmapError, match="unknown split 'tset'"):
        simulate_dataset(tiles, tmp_path / "bad", config(), workers=1, only_splits=("tset",))
    assert not (tmp_path / "bad").exists()


def test_a_dataset_records_its_simulator_and_warns_when_resumed_with_another(
    tiles, tmp_path, monkeypatch
):
    """The MuJoCo release decides labels near a threshold (docs/bench/label_agreement.txt):
    the dataset records it, and a resume under another release warns and names the one to
    install, and both are listed."""
    import mujoco

    from mtrmap.sim import batch

    out = simulate_dataset(tiles, tmp_path / "d", config(samples=32), workers=1)
    first = json.loads((out / "manifest.json").read_text())["simulated_with"]
    assert [r["mujoco"] for r in first] == [mujoco.__version__] and first[0]["machine"]
    other = {"mujoco": "0.0.1", "machine": first[0]["machine"]}
    monkeypatch.setattr(batch, "simulator_record", lambda: other)
    with pytest.warns(UserWarning, match=f"pip install mujoco=={mujoco.__version__}"):
        simulate_dataset(tiles, out, config(samples=32), workers=1)
    assert json.loads((out / "manifest.json").read_text())["simulated_with"] == [*first, other]


def test_split_fractions_follow_the_paper():
    splits = assign_splits(100, PlanConfig(), seed=0)
    assert (splits.count("train"), splits.count("val"), splits.count("test")) == (70, 15, 15)


def test_killed_run_resumes_to_the_identical_dataset(tiles, tmp_path):
    reference = simulate_dataset(tiles, tmp_path / "ref", config(192), workers=1)
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "mtrmap",
        "simulate",
        "--terrains",
        str(tiles),
        "--out",
        str(out),
        "--config",
        str(reference / "plan.json"),
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "shards").glob("*.parquet"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list((out / "shards").glob("*.parquet")))
    assert 0 < done < len(shard_digests(reference)), "the kill must land half-way"
    assert not (out / "manifest.json").exists()
    # the kill may leave a temporary behind, never a half-written file under a shard's name
    finished = dict(shard_digests(reference))
    for shard in (out / "shards").glob("*.parquet"):
        assert sha256_file(shard) == finished[shard.name], f"{shard.name} is half-written"
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert shard_digests(out) == shard_digests(reference)
    assert not list(out.rglob("*.tmp")), "the resumed run must clear the killed run's temporaries"
    with pytest.raises(MtrmapError, match="not a finished"):
        Dataset(tmp_path / "nowhere")


def test_rerun_with_another_config_is_refused(tiles, tmp_path):
    simulate_dataset(tiles, tmp_path / "g", config(32), workers=1)
    with pytest.raises(MtrmapError, match="another configuration"):
        simulate_dataset(tiles, tmp_path / "g", config(64), workers=1)


def test_missing_terrain_folder_is_a_clear_error(tmp_path):
    with pytest.raises(MtrmapError, match="does not exist"):
        simulate_dataset(tmp_path / "nope", tmp_path / "out", config())


def test_tiles_of_any_size_and_resolution(tmp_path):
    write_tiles(tmp_path / "t", TileConfig(size_m=4.0, resolution_m=0.05), 1, seed=0, workers=1)
    ds = Dataset(simulate_dataset(tmp_path / "t", tmp_path / "d", config(24, force_split="train")))
    assert len(ds.samples()["label"]) == 24
    assert ds.tile(0)[0].resolution == pytest.approx(0.05)


@pytest.mark.parametrize(
    "text, message",
    [
        ("a,b\n1,2\n", "lacks column"),
        ("x,y,heading_deg\n1,2,north\n", "line 2"),
        ("x,y,heading_deg\n", "no poses"),
        ("x,y,heading_deg\n1,nan,3\n", "finite"),
    ],
)
def test_malformed_poses_file(tmp_path, text, message):
    (tmp_path / "p.csv").write_text(text)
    with pytest.raises(MtrmapError, match=message):
        read_poses(tmp_path / "p.csv")


def test_pose_mode_cli_writes_labels_and_invalid_rows(tmp_path):
    from mtrmap.io import save_elevation
    from mtrmap.terrain import probes as probe_terrains

    save_elevation(probe_terrains.flat(), tmp_path / "flat.npz")
    (tmp_path / "p.csv").write_text("x,y,heading_deg\n3.22,3.22,45\n0.05,0.05,0\n")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mtrmap",
            "simulate",
            "--terrain",
            str(tmp_path / "flat.npz"),
            "--poses",
            str(tmp_path / "p.csv"),
            "--out",
            str(tmp_path / "r.csv"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    import csv

    rows = list(csv.DictReader(open(tmp_path / "r.csv")))
    assert rows[0]["label"] == "1" and rows[1]["label"] == "-1"  # off the map: invalid
    assert "edge" in rows[1]["reason"]


def test_ray_backend_gives_the_local_result(tiles, tmp_path):
    import importlib.util

    if importlib.util.find_spec("ray") is None:  # not imported here: init_ray configures it first
        pytest.skip("ray is not installed (pip install 'mtrmap[cluster]')")
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    local = simulate_dataset(tiles, tmp_path / "local", config(64), workers=1)
    on_ray = simulate_dataset(tiles, tmp_path / "ray", config(64), backend="ray")
    assert shard_digests(local) == shard_digests(on_ray)
    import ray

    assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}
    ray.shutdown()


def test_one_process_simulating_two_datasets_never_reuses_the_first_terrain(tmp_path):
    """In-process runs (one worker, or one shard) keep the last tile's MuJoCo model for the next
    shard of that tile; a second dataset whose tile 0 is another terrain, or whose physics is
    another, must be simulated on its own terrain and physics (a cache keyed by the tile index
    alone once labelled a boxes tile with the stairs tile simulated before it)."""
    import dataclasses

    from mtrmap.sim.config import PhysicsConfig, SimConfig

    cfg = SimulateConfig(plan=PlanConfig(samples=24, shard_size=250, edge_margin_m=1.2))
    runs = {}
    for kind in ("stairs", "boxes"):
        write_tiles(tmp_path / kind, TileConfig(size_m=5.0, kinds=(kind,), blocks=1), 1, 0, 1)
        simulate_dataset(tmp_path / kind, tmp_path / f"{kind}_data", cfg, workers=1)
        runs[kind] = Dataset(tmp_path / f"{kind}_data").samples()
    assert set(runs["stairs"]["kind"]) == {"stairs"} and set(runs["boxes"]["kind"]) == {"boxes"}
    slow = dataclasses.replace(PhysicsConfig(), timestep_s=0.002)
    fine = dataclasses.replace(cfg, sim=SimConfig(physics=slow))
    simulate_dataset(tmp_path / "boxes", tmp_path / "boxes_fine", fine, workers=1)
    again = Dataset(tmp_path / "boxes_fine").samples()
    # the same samples, simulated with the other step: the raw outcomes differ somewhere
    assert np.array_equal(again["row"], runs["boxes"]["row"])
    assert not np.array_equal(again["progress_m"], runs["boxes"]["progress_m"])


def test_step_refinement_simulates_samples_near_the_refined_kinds_at_the_fine_step(tmp_path):
    """With ``refine``, the samples within reach of a refined kind's cell get exactly the
    outcomes of a whole run at the fine step and every other sample those of a run at the
    dataset's step; a config that refines nothing is recorded as before (old datasets resume)."""
    import dataclasses

    from mtrmap.data.dataset import cells_near_kinds
    from mtrmap.sim.config import PhysicsConfig, SimConfig
    from mtrmap.sim.shard import StepRefinement, plan_record

    write_tiles(tmp_path / "t", TileConfig(size_m=6.0, kinds=("flat", "step"), blocks=2), 1, 3, 1)
    base = SimulateConfig(plan=PlanConfig(samples=48, shard_size=16, edge_margin_m=1.2))
    fine = dataclasses.replace(
        base, sim=SimConfig(physics=dataclasses.replace(PhysicsConfig(), timestep_s=0.002))
    )
    refine = StepRefinement(kinds=("step",), timestep_s=0.002, reach_m=0.5)
    mixed = dataclasses.replace(base, refine=refine)
    runs = {}
    for name, cfg in (("base", base), ("fine", fine), ("mixed", mixed)):
        simulate_dataset(tmp_path / "t", tmp_path / name, cfg, workers=1)
        runs[name] = Dataset(tmp_path / name).samples()
    emap, kind_map, names = Dataset(tmp_path / "mixed").tile(0)
    near = cells_near_kinds(kind_map, names, ("step",), 0.5, emap.resolution)
    refined = near[runs["mixed"]["row"], runs["mixed"]["col"]]
    assert 0 < refined.sum() < refined.size
    for column in ("progress_m", "max_pitch_rad", "settle_time_s"):
        got, coarse, want = (runs[n][column] for n in ("mixed", "base", "fine"))
        np.testing.assert_array_equal(got[refined], want[refined], err_msg=column)
        np.testing.assert_array_equal(got[~refined], coarse[~refined], err_msg=column)
    # the refined samples are ones whose outcome the step changes
    assert not np.array_equal(
        runs["base"]["progress_m"][refined], runs["fine"]["progress_m"][refined]
    )
    assert "refine" not in plan_record(base) and plan_record(mixed)["refine"]["kinds"] == ["step"]
    with pytest.raises(MtrmapError, match="refine.kinds.*'lava'"):
        StepRefinement(kinds=("lava",))


def _experiment(name: str, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).parents[1] / "experiments"))
    return importlib.import_module(name)


def test_a_split_relabelled_at_another_step_keeps_its_samples(tiles, tmp_path, monkeypatch):
    """experiments/relabel.py: the test split simulated again holds the same poses; at the
    dataset's own step it has the same labels, and every tile stays readable by its index."""
    relabel = _experiment("relabel", monkeypatch)
    data = simulate_dataset(tiles, tmp_path / "orig", config(), workers=2)
    step = config().sim.physics.timestep_s
    n, _ = relabel.relabel(data, tmp_path / "same", "test", step, workers=1)
    original, again = Dataset(data), Dataset(tmp_path / "same")
    assert n == len(original.samples("test")["label"])
    np.testing.assert_array_equal(again.samples("test")["label"], original.samples("test")["label"])
    with pytest.raises(MtrmapError, match="lists train tiles but holds no samples of them"):
        again.samples("train")
    assert [t.index for t in again.tiles] == [t.index for t in original.tiles]
    for record in original.tiles:
        np.testing.assert_array_equal(
            again.tile(record.index)[0].heights, original.tile(record.index)[0].heights
        )
    again.verify()
    relabel.relabel(data, tmp_path / "fine", "test", step / 4, workers=2)
    report = relabel.agreement(data, tmp_path / "fine", "test")  # raises if the poses moved
    assert report.startswith(f"label agreement on {n} samples")
    with pytest.raises(MtrmapError, match="new folder"):
        relabel.relabel(data, data, "test", step, workers=1)


def test_label_noise_drives_the_moved_poses(tiles, tmp_path, monkeypatch):
    """experiments/label_noise.py: without a move every sample of a two-tile split is driven
    again to the label it has (deterministic physics, the dataset's own config, results put
    back in sample order); with one, every pose is moved, and by no more than asked."""
    noise = _experiment("label_noise", monkeypatch)
    data = simulate_dataset(tiles, tmp_path / "d", config(), workers=2)
    s = Dataset(data).samples("train")
    assert len(np.unique(s["tile_index"])) == 2
    label, again, kinds = noise.jittered_labels(data, "train", 10_000, 0.0, 0.0, workers=2)
    assert len(label) == len(kinds) == int((s["label"] >= 0).sum())  # all, when fewer than asked
    np.testing.assert_array_equal(again, label)

    poses = []
    run = Rollout.run
    monkeypatch.setattr(
        Rollout, "run", lambda self, x, y, h: poses.append((x, y, h)) or run(self, x, y, h)
    )
    label, again, _ = noise.jittered_labels(data, "test", 12, 0.02, np.radians(3), workers=1)
    t = Dataset(data).samples("test")
    start = {(round(x, 6), round(y, 6)) for x, y in zip(t["x"], t["y"], strict=True)}
    assert len(poses) == len(label) == 12
    for x, y, h in poses:
        near = min(max(abs(x - a), abs(y - b)) for a, b in start)
        assert 0 < near <= 0.02 + 1e-9  # moved, within the shift, from some sample's cell
        turn = abs((h + np.pi / 8) % (np.pi / 4) - np.pi / 8)  # from the nearest bin heading
        assert 0 < turn <= np.radians(3) + 1e-9


def test_info_resimulates_shards_and_finds_them_byte_identical(tiles, tmp_path, capsys):
    """``mtrmap info --resimulate``: a shard made again from scratch on this machine, with
    the dataset's MuJoCo, is the same file; one whose labels were altered is caught."""
    from mtrmap.cli import main
    from mtrmap.data.dataset import read_table, write_table
    from mtrmap.sim.verify import resimulate_shards

    out = simulate_dataset(tiles, tmp_path / "d", config(samples=48), workers=1)
    assert main(["info", str(out), "--resimulate", "2"]) == 0
    assert "2 / 2 re-simulated shards byte-identical" in capsys.readouterr().out
    shard = next((out / "shards").iterdir())
    table = read_table(shard)
    table["label"] = 1 - table["label"].clip(0, 1)  # every label flipped
    write_table(shard, table)
    checks = {c.file: c for c in resimulate_shards(out, 99)}
    altered = checks[shard.name]
    assert not altered.identical and altered.labels_differ == altered.samples
    assert all(c.identical for name, c in checks.items() if name != shard.name)


def test_simulate_with_a_robot_file_keeps_it_and_labels_for_its_size(tiles, tmp_path):
    """A skid robot 1.5x the Hunter SE's size: the plan records its drive and the label limits
    that scale with size (lateral with the width, displacement with the length); the dataset
    keeps the file, so a model trained on it records the steering too."""
    from mtrmap.robots import RobotFile, dataset_robot, save_robot

    h = RobotSpec()
    big = dataclasses.replace(
        h, name="big_skid", drive="skid", length_m=1.5 * h.length_m, width_m=1.5 * h.width_m,
        chassis_width_m=1.5 * h.chassis_width_m, wheelbase_m=1.5 * h.wheelbase_m,
        track_m=1.5 * h.track_m,
    )  # fmt: skip
    robot_path, out = tmp_path / "big.yaml", tmp_path / "data"
    save_robot(RobotFile(robot=big), robot_path)
    args = ["simulate", "--terrains", str(tiles), "--out", str(out), "--samples", "32"]
    assert main([*args, "--workers", "1", "--robot", str(robot_path)]) == 0
    plan = json.loads((out / "plan.json").read_text())["config"]
    assert plan["sim"]["robot"]["drive"] == "skid"
    assert plan["labels"]["lateral_m"] == pytest.approx(0.09)
    assert plan["labels"]["displacement_m"] == pytest.approx(0.75)
    assert plan["labels"]["time_s"] == LabelThresholds().time_s  # not a size
    ds = Dataset(out)
    assert ds.robot() == big and dataset_robot(out, ds.robot()).robot == big
    # the Hunter SE's plan keeps its old form: no drive field, the paper's limits
    hunter = plan_record(config())
    assert "drive" not in hunter["sim"]["robot"] and hunter["labels"]["lateral_m"] == 0.06


def test_a_plan_records_the_wheel_armature_only_when_it_is_set():
    """Datasets made before the armature existed (all of them: bare wheels) keep their plan,
    and so resume; a dataset labelled with geared wheels says so."""
    bare = plan_record(config())
    assert "wheel_armature_mass_ratio" not in bare["sim"]["physics"]
    physics = dataclasses.replace(config().sim.physics, wheel_armature_mass_ratio=1.0)
    geared = dataclasses.replace(config(), sim=dataclasses.replace(config().sim, physics=physics))
    assert plan_record(geared)["sim"]["physics"]["wheel_armature_mass_ratio"] == 1.0
