"""``mtrmap pipeline``: terrain -> simulate -> teacher -> soft labels + distill -> evaluate ->
benchmark -> report, each stage skipped when its output exists and matches its config.

Run folder::

    DIR/pipeline.yaml       the resolved configuration of every stage
    DIR/tiles/              terrain tiles             (mtrmap terrain)
    DIR/data/               the simulated dataset     (mtrmap simulate)
    DIR/teacher/best        the UniTraT teacher       (mtrmap train-teacher)
    DIR/student/best        the MultiTCNN student     (mtrmap distill)
    DIR/eval_{val,test}.json, DIR/bench.json, DIR/report.md, DIR/report.json, DIR/figures/
    DIR/timings.json        wall-clock seconds of each stage (summed over resumed runs)
    DIR/robot.yaml          the robot file of --robot, if one was given

A killed run continues where it stopped: finished tiles and shards are kept, training resumes
from its last checkpoint, and finished evaluations are not repeated.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from mtrmap.config import from_dict, load_config, merge_dicts, require, save_config, to_dict
from mtrmap.data.dataset import MANIFEST, Dataset
from mtrmap.errors import MtrmapError
from mtrmap.evaluation.baseline import attach_baseline
from mtrmap.evaluation.bench import run_bench
from mtrmap.evaluation.calibrate import attach_temperature, attach_unseen_penalty
from mtrmap.evaluation.evaluate import evaluate
from mtrmap.evaluation.report import write_report
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.models.checkpoint import read_meta
from mtrmap.presets import load_preset
from mtrmap.robot import receptive_field_for, teacher_patch_for, uni_patch_reach
from mtrmap.robots import ROBOT_FILE, RobotFile, load_robot, save_robot, simulate_with_robot
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig
from mtrmap.train.distill import StudentConfig, distill
from mtrmap.train.loop import same_recipe
from mtrmap.train.teacher import TeacherConfig, train_teacher


@dataclass(frozen=True)
class TerrainStage:
    """How many tiles of which kind."""

    count: int = 299
    tile: TileConfig = field(default_factory=TileConfig)

    def __post_init__(self) -> None:
        require(self, count="[1, inf)")


@dataclass(frozen=True)
class PipelineConfig:
    """Every stage's config; ``seed`` is the root seed of terrain, simulation and training."""

    seed: int = 0
    terrain: TerrainStage = field(default_factory=TerrainStage)
    simulate: SimulateConfig = field(default_factory=SimulateConfig)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    student: StudentConfig = field(default_factory=StudentConfig)
    bench_repeats: int = 5

    def __post_init__(self) -> None:
        require(self, seed="[0, inf)", bench_repeats="[1, inf)")


def pipeline_config(
    preset: str, overrides: dict | None = None, seed: int | None = None
) -> PipelineConfig:
    """Defaults <- preset <- overrides (a user file), with the root seed applied to every stage."""
    values = merge_dicts(to_dict(PipelineConfig()), load_preset(preset))
    values = merge_dicts(values, overrides or {})
    if seed is not None:
        values["seed"] = seed
    s = values["seed"]
    values["simulate"]["seed"] = s
    values["teacher"]["train"]["seed"] = s
    values["student"]["train"]["seed"] = s
    return from_dict(PipelineConfig, values, where=f"pipeline preset {preset!r}")


STAGES = ("terrain", "simulate", "teacher", "distill", "evaluate", "bench", "report")
TIMINGS = "timings.json"  # DIR/timings.json: wall-clock seconds of each stage


def with_robot(cfg: PipelineConfig, robot: RobotFile) -> PipelineConfig:
    """``cfg`` simulating, labelling and so training for ``robot`` (``--robot``): its body and
    drive simulated, its size-scaled label limits, a teacher patch and a student receptive
    field that hold its sweep with the Hunter SE's margins (:func:`~mtrmap.robot.teacher_patch_for`,
    :func:`~mtrmap.models.multitcnn.covering`; the preset's where they already do).

    Raises:
        MtrmapError: a drive the simulation cannot drive (before anything is simulated).
    """
    from mtrmap.models.multitcnn import covering

    robot.require_simulated()
    res = cfg.terrain.tile.resolution_m
    teacher = cfg.teacher.model
    patch = teacher_patch_for(robot.robot, res, teacher.token_patch)
    teacher = dataclasses.replace(teacher, patch_cells=max(teacher.patch_cells, patch))
    model = covering(cfg.student.model, receptive_field_for(robot.robot, res))
    # Samples keep far enough from a tile's edge that the teacher's patch, at any heading, and
    # the student's field stay on the tile.
    reach = uni_patch_reach(robot.robot, teacher.patch_cells, res)
    reach = max(reach, model.receptive_field * res / 2)
    plan = cfg.simulate.plan
    margin = max(plan.edge_margin_m, math.ceil(reach * 1000) / 1000)  # mm, never short
    plan = dataclasses.replace(plan, edge_margin_m=margin)
    simulate = dataclasses.replace(simulate_with_robot(cfg.simulate, robot), plan=plan)
    return dataclasses.replace(
        cfg,
        simulate=simulate,
        teacher=dataclasses.replace(cfg.teacher, model=teacher),
        student=dataclasses.replace(cfg.student, model=model),
    )


def run_pipeline(
    out: Path,
    cfg: PipelineConfig,
    device: str = "cpu",
    workers: int = 0,
    robot: RobotFile | None = None,
) -> dict:
    """Run every stage not yet done; returns the report dict. ``robot``: the robot file the
    config was made for (:func:`with_robot`), kept as ``DIR/robot.yaml`` and in the dataset, so
    that the models record its steering too."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "pipeline.yaml"
    if cfg_path.is_file():
        if to_dict(load_config(PipelineConfig, cfg_path)) != to_dict(cfg):
            raise MtrmapError(f"{out} was made with another pipeline config; use another --out")
    robot_path = out / ROBOT_FILE
    if robot_path.is_file() and (robot is None or not load_robot(robot_path).same_robot(robot)):
        raise MtrmapError(f"{out} was made for the robot in {robot_path}; use another --out")
    if robot is not None:
        if to_dict(robot.robot) != to_dict(cfg.simulate.sim.robot):
            raise MtrmapError("the pipeline config simulates another robot than --robot's")
        save_robot(robot, robot_path)
    save_config(cfg, cfg_path)
    timings_path = out / TIMINGS
    timings = json.loads(timings_path.read_text()) if timings_path.is_file() else {}
    for i, stage in enumerate(STAGES, start=1):
        print(f"[{i}/{len(STAGES)}] {stage}", flush=True)
        start = time.perf_counter()
        _STAGE_FUNCS[stage](out, cfg, device, workers)
        # seconds per stage, summed over the runs that resumed it (a skipped stage adds ~0)
        timings[stage] = round(timings.get(stage, 0.0) + time.perf_counter() - start, 1)
        atomic_write_bytes(timings_path, (json.dumps(timings, indent=1) + "\n").encode())
    report = json.loads((out / "report.json").read_text())
    print(f"report: {out / 'report.md'}")
    return report


def _terrain(out, cfg, device, workers):
    write_tiles(out / "tiles", cfg.terrain.tile, cfg.terrain.count, cfg.seed, workers=workers)


def _simulate(out, cfg, device, workers):
    data = out / "data"
    # a dataset made with --only-splits is resumed to the whole plan
    if not (data / MANIFEST).is_file() or Dataset(data).unsimulated_splits:
        simulate_dataset(out / "tiles", data, cfg.simulate, workers=workers)
    if (out / ROBOT_FILE).is_file():
        shutil.copyfile(out / ROBOT_FILE, data / ROBOT_FILE)


def _finished(run: Path, stage_cfg) -> bool:
    """Whether a training run is complete, refusing one trained with another config."""
    last = run / "last"
    if not last.exists():
        return False
    meta = read_meta(last)
    if meta.get("model") != to_dict(stage_cfg.model) or not same_recipe(
        meta.get("train"), stage_cfg.train
    ):
        raise MtrmapError(f"{run} was trained with another config; use another --out")
    return (run / "best").exists() and meta["epoch"] >= stage_cfg.train.epochs - 1e-9


def _teacher(out, cfg, device, workers):
    if not _finished(out / "teacher", cfg.teacher):
        train_teacher(out / "data", out / "teacher", cfg.teacher, device)
    _attach_baseline(out / "teacher" / "best", out / "data", cfg)


def _distill(out, cfg, device, workers):
    if not _finished(out / "student", cfg.student):
        distill(out / "data", out / "teacher" / "best", out / "student", cfg.student, device)
    _attach_baseline(out / "student" / "best", out / "data", cfg)
    attach_temperature(out / "student" / "best", out / "data")
    attach_unseen_penalty(out / "student" / "best", out / "data")  # mask-input students only


def _attach_baseline(checkpoint: Path, data: Path, cfg: PipelineConfig) -> None:
    """The geometric baseline, fitted on the run's training split, into the checkpoint's
    metadata (fitted once: the student's comes from the teacher's cache entry)."""
    attach_baseline(checkpoint, data, cfg.teacher.model.patch_cells)


def _evaluate(out, cfg, device, workers):
    for split in ("val", "test"):
        path = out / f"eval_{split}.json"
        if path.is_file():
            continue
        student, teacher = out / "student" / "best", out / "teacher" / "best"
        evaluate(student, out / "data", split, device, json_out=path, teacher=teacher)


def _bench(out, cfg, device, workers):
    if not (out / "bench.json").is_file():
        run_bench(
            out / "student" / "best",
            teacher=out / "teacher" / "best",
            json_out=out / "bench.json",
            repeats=cfg.bench_repeats,
        )


def _report(out, cfg, device, workers):
    write_report(out)


_STAGE_FUNCS = {
    "terrain": _terrain,
    "simulate": _simulate,
    "teacher": _teacher,
    "distill": _distill,
    "evaluate": _evaluate,
    "bench": _bench,
    "report": _report,
}
