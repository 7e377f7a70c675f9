"""Packaging a pipeline run's models with a model card (``mtrmap ship``).

Copies the run's best teacher and student checkpoints (weights and metadata, no optimiser
state) into a folder -- by default the package's own ``pretrained/`` -- with the weights'
SHA-256 in each ``checkpoint.json``, and writes
``MODEL_CARD.md`` from the run's report: data, recipe, seeds, test accuracy of teacher,
student and geometric baseline, speed, and known limits.
"""

from __future__ import annotations

import json
import math
import shutil
from importlib import resources
from pathlib import Path

import yaml

from mtrmap import __version__
from mtrmap.drives import DEFAULT_DRIVE, drive_of
from mtrmap.errors import MtrmapError
from mtrmap.evaluation.baseline import attach_baseline
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.models.checkpoint import (
    FILES_SHA256,
    WEIGHTS,
    parse_weights,
    read_checked,
    read_meta,
    sha256_hex,
    write_meta,
)


def default_target() -> Path:
    return Path(str(resources.files("mtrmap").joinpath("pretrained")))


def ship(run: Path, target: Path | None = None) -> Path:
    """Copy ``run``'s models into ``target`` and write the model card; returns ``target``."""
    run, target = Path(run), Path(target or default_target())
    report_path = run / "report.json"
    if not report_path.is_file():
        raise MtrmapError(f"{run} has no report.json: finish the pipeline first (mtrmap pipeline)")
    target.mkdir(parents=True, exist_ok=True)
    patch_cells = read_meta(run / "teacher" / "best")["model"]["patch_cells"]
    for name in ("teacher", "student"):
        src, dst = run / name / "best", target / name
        if not (src / WEIGHTS).is_file():
            raise MtrmapError(f"{src} has no weights")
        copy_checkpoint(src, dst)
        # a run trained before checkpoints carried the baseline gets it here, from its data
        baseline = attach_baseline(dst, run / "data", patch_cells)
    add_onnx(target / "student")
    report = json.loads(report_path.read_text())
    cfg = (run / "pipeline.yaml").read_text()
    student_meta = read_meta(target / "student")
    card = model_card(
        report,
        cfg,
        baseline,
        provenance(target),
        student_meta.get("temperature"),
        student_meta.get("unseen_penalty"),
        student_meta.get("robot_file"),
    )
    atomic_write_bytes(target / "MODEL_CARD.md", card.encode())
    shutil.copyfile(report_path, target / "report.json")
    return target


def copy_checkpoint(src: Path, dst: Path) -> None:
    """Copy checkpoint ``src``'s weights and metadata (no optimiser state) to ``dst``. The
    weights are checked on the way and their SHA-256 recorded, so the shipped model is checked
    wherever it is installed, also when the run predates checksums."""
    meta = read_meta(src)
    data, sha = read_checked(src, WEIGHTS, meta)
    parse_weights(data, src)  # a truncated file of a run without checksums is caught here
    meta[FILES_SHA256] = {WEIGHTS: sha}  # the state.pt entry stays behind with state.pt
    meta["release"] = release_name()
    shutil.rmtree(dst, ignore_errors=True)
    dst.mkdir(parents=True)
    (dst / WEIGHTS).write_bytes(data)
    write_meta(dst, meta)


def release_name(version: str = __version__) -> str:
    """The model release a package version ships: 'v0.5' for 0.5.x."""
    major, minor = version.split(".")[:2]
    return f"v{major}.{minor}"


def add_onnx(student: Path) -> Path:
    """Export student checkpoint ``student`` to ``student/student.onnx`` (checked against
    PyTorch, stamped with the weights' hash) and record the file's SHA-256 in its
    ``checkpoint.json``: the runtime install maps with it and has no PyTorch to export one."""
    from mtrmap.mapping.export import ONNX_NAME, export_onnx

    path, _ = export_onnx(student, student / ONNX_NAME)
    meta = read_meta(student)
    meta[FILES_SHA256] = {**meta.get(FILES_SHA256, {}), ONNX_NAME: sha256_hex(path.read_bytes())}
    write_meta(student, meta)
    return path


def provenance(models: Path) -> str:
    """A note when the shipped teacher and student were trained on different datasets (a
    student distilled from an earlier run's teacher), naming both manifests' checksums."""
    teacher = read_meta(models / "teacher")["dataset_sha256"]
    student = read_meta(models / "student")["dataset_sha256"]
    if teacher == student:
        return ""
    return (
        f"The student was distilled on the dataset above (manifest sha256 {student[:16]}) from "
        f"a teacher trained earlier on another generation of it (manifest sha256 "
        f"{teacher[:16]}); the test scores below are both models' on the student's dataset."
    )


def _acc(report: dict, split: str, name: str) -> str:
    m = report[split][name]
    return f"{100 * m['accuracy']:.2f} % ({100 * m['balanced_accuracy']:.2f} % balanced)"


def dataset_commands(cfg: dict) -> list[str]:
    """The shell lines that regenerate a run's dataset from its resolved pipeline config:
    `mtrmap terrain` with the options the release preset sets, and `mtrmap simulate` with the
    run's whole simulation config (step, refinement, robot, plan) written to a file first,
    for the test split only (the whole plan, every tile; dropping the option adds the rest)."""
    terrain = cfg["terrain"]
    weights = terrain["tile"].get("kind_weights") or {}
    extra = (
        " --kind-weights " + ",".join(f"{k}={v:g}" for k, v in weights.items()) if weights else ""
    )
    return [
        f"mtrmap terrain  --out tiles --count {terrain['count']} --seed {cfg['seed']}{extra}",
        "cat > simulate.yaml <<'EOF'",
        yaml.safe_dump(cfg["simulate"], sort_keys=False).rstrip(),
        "EOF",
        f"mtrmap simulate --terrains tiles --out data --config simulate.yaml --seed {cfg['seed']}"
        " --only-splits test",
    ]


def baseline_section(entry: dict) -> list[str]:
    """The model card's lines on the geometric baseline thresholds that ship with the model."""
    t = entry["thresholds"]
    return [
        "## Geometric baseline",
        "",
        f"Thresholds fitted on {entry['samples']} patches of the training split (dataset "
        f"manifest sha256 {entry['fitted_on'][:16]}), stored in both checkpoints' "
        "`checkpoint.json` under `geometric_baseline`; `mtrmap evaluate` scores the baseline "
        "with them on any dataset (`--baseline-fit DATA` refits). A patch is traversable when "
        "every feature is below its threshold:",
        "",
        "| feature | threshold |",
        "|---|---|",
        f"| pitch uphill | {math.degrees(t['pitch_up']):.1f} deg |",
        f"| pitch downhill | {math.degrees(t['pitch_down']):.1f} deg |",
        f"| roll | {math.degrees(t['roll_max']):.1f} deg |",
        f"| step between neighbouring cells | {100 * t['step_max_m']:.1f} cm |",
        f"| roughness (residual from a plane) | {100 * t['roughness_max_m']:.1f} cm |",
        "",
    ]


def robot_line(robot: dict, robot_file: dict | None = None) -> str:
    """The robot a run was simulated with, from its resolved config's ``RobotSpec`` and the
    student's ``robot_file`` record (its content's SHA-256), when it has one."""
    digest = f"; robot file sha256 {robot_file['sha256'][:16]}" if robot_file else ""
    return (
        f"{robot['name']} ({robot.get('drive', 'ackermann')} drive, {robot['length_m']:g} x "
        f"{robot['width_m']:g} x {robot['height_m']:g} m long x wide x high, "
        f"{robot['mass_kg']:g} kg{digest}; its RobotSpec is `simulate.sim.robot` in the recipe "
        "below)"
    )


def io_line(cfg: dict) -> str:
    """What the student reads and writes, from its resolved config."""
    res = cfg["terrain"]["tile"]["resolution_m"]
    symmetric = (
        " The 8 maps turn and mirror exactly with the terrain (weights tied by the square's "
        "symmetries)."
        if cfg["student"]["model"].get("symmetric")
        else ""
    )
    if not cfg["student"]["model"].get("mask_input"):
        return (
            f"Input: complete elevation maps at {res:g} m (an output is unknown when any cell of "
            "its 45 x 45 receptive field is). Output: P(traversable) for 8 headings per cell."
            + symmetric
        )
    return (
        f"Input: elevation maps at {res:g} m with NaN where unknown, as a robot's lidar makes "
        "them (the student reads the unknown mask; no hole filling needed). Output: "
        "P(traversable) for 8 headings per cell, NaN where less than half of the robot's "
        "footprint at that cell and heading was observed, and the observed share (`observed`)."
        + symmetric
    )


def data_lines(cfg: dict, counts: dict) -> list[str]:
    """The model card's data paragraph: terrain kinds, samples, lidar views."""
    from mtrmap.terrain.tile import TileConfig

    tile = cfg["terrain"]["tile"]
    kinds = tile["kinds"] or TileConfig().kind_names  # empty: every registered kind
    weights = tile.get("kind_weights") or {}
    drawn = f"; drawn more often: {', '.join(f'{k} x{v:g}' for k, v in weights.items())}"
    lines = [
        f"Procedural tiles ({tile['size_m']:g} m x {tile['size_m']:g} m, "
        f"{tile['resolution_m']:g} m cells) of {len(kinds)} terrain kinds "
        f"({', '.join(kinds)}{drawn if weights else ''}), simulated in MuJoCo with the "
        f"paper's label rules. Samples: {json.dumps(counts)}. Splits are by tile.",
    ]
    sensor = cfg["student"].get("sensor", {})
    if sensor.get("fraction"):
        lines += [
            "",
            f"Privileged distillation: {sensor['fraction']:.0%} of the student's training crops "
            f"read one of {sensor['views_per_tile']} simulated lidar maps of their tile "
            f"({', '.join(sensor['lidars'])}; {sensor['poses'][0]}-{sensor['poses'][1]} poses "
            f"per trajectory; mount {sensor['mount_z_m'][0]:g}-{sensor['mount_z_m'][1]:g} m; "
            f"range noise x{sensor['noise_scale'][0]:g}-{sensor['noise_scale'][1]:g}; dropout "
            f"{sensor['dropout'][0]:g}-{sensor['dropout'][1]:g}); the teacher's soft labels "
            "come from the clean terrain.",
        ]
    return lines


def _clean_rates(unseen: dict) -> str:
    """The clean-map rates the penalty was fitted to (older checkpoints carry the first only)."""
    same = unseen.get("clean_false_traversable_rate_same_samples")
    if same is None:
        return f"at the same samples {unseen['clean_false_traversable_rate']:.1%}"
    return (
        f"{unseen['clean_false_traversable_rate']:.1%} (the lower of {same:.1%} at the same "
        f"samples and {unseen['clean_false_traversable_rate_split']:.1%} over the split)"
    )


def _penalty_rule(unseen: dict) -> str:
    """How b was chosen, for checkpoints that record both candidates."""
    if "balanced_value" not in unseen:  # fitted before the balanced b: the safety b alone
        return ""
    note = f" ({unseen['note']})" if unseen.get("note") else ""
    return (
        f"; b is the larger of the safety b {unseen['safety_value']:.2f} (the smallest with no "
        f'more false "go" than that) and the balanced b {unseen["balanced_value"]:.2f} (the '
        f"best balanced accuracy there: {unseen['balanced_accuracy_before']:.1%} -> "
        f"{unseen['balanced_accuracy_after']:.1%}){note}"
    )


def calibration_lines(temperature: dict | None, unseen: dict | None = None) -> list[str]:
    if not temperature:
        return []
    unseen_lines = []
    if unseen:
        unseen_lines = [
            f"Unseen penalty: where part of the footprint is unseen, P = sigmoid(logit - b (1 - "
            f"observed)), b = {unseen['value']:.2f}, fitted on the {unseen['fitted_on']} "
            f"({unseen['samples']} samples): false-traversable rate there "
            f"{unseen['false_traversable_rate_before']:.1%} -> "
            f"{unseen['false_traversable_rate_after']:.1%}, the model's own on the clean tiles "
            f"{_clean_rates(unseen)}{_penalty_rule(unseen)}. Stored as "
            "`unseen_penalty`; `mtrmap map --unseen-penalty 0` turns it off.",
            "",
        ]
    return [
        "## Calibration",
        "",
        f"Temperature scaling: P = sigmoid(logit difference / T), T = {temperature['value']:.3f}, "
        f"fitted on the {temperature['fitted_on']} ({temperature['samples']} samples; expected "
        f"calibration error there {temperature['ece_before']:.3f} -> "
        f"{temperature['ece_after']:.3f}). Stored as `temperature` in the student's "
        "`checkpoint.json` and applied by MTrMapper on every backend.",
        "",
        *unseen_lines,
    ]


def _downhill_rule(robot: dict) -> str:
    """Who slides down a steep slope and still counts as descending it, for ``robot``'s drive:
    an Ackermann robot brakes only its driven rear wheels, a skid robot every wheel."""
    if not drive_of(robot.get("drive", DEFAULT_DRIVE)).all_wheels_driven:
        return "a rear-braked robot that slides slowly down a steep slope"
    return "a robot that slides slowly down a steep slope with every wheel braked"


def model_card(
    report: dict,
    pipeline_yaml: str,
    baseline: dict | None = None,
    provenance: str = "",
    temperature: dict | None = None,
    unseen: dict | None = None,
    robot_file: dict | None = None,
) -> str:
    """MODEL_CARD.md from a run's report and resolved config (robot, tiles and resolution
    included), with the shipped baseline thresholds (``geometric_baseline`` entry) when given,
    a ``provenance`` note on where the checkpoints' data came from, and the student's
    calibration (``temperature`` and ``unseen_penalty`` entries)."""
    test, bench, counts = report["test"], report["bench"], report["counts"]
    cfg = yaml.safe_load(pipeline_yaml)
    robot, tile = cfg["simulate"]["sim"]["robot"], cfg["terrain"]["tile"]
    res = tile["resolution_m"]
    lines = [
        "# mtrmap shipped model: MultiTCNN student distilled from a UniTraT teacher",
        "",
        f"Robot: {robot_line(robot, robot_file)}. {io_line(cfg)}",
        "",
        "## Data",
        "",
        *data_lines(cfg, counts),
        *([provenance, ""] if provenance else []),
        "",
        "## Recipe and seeds",
        "",
        "```yaml",
        pipeline_yaml.strip(),
        "```",
        "",
        "## Test accuracy (held-out tiles)",
        "",
        "| model | test accuracy |",
        "|---|---|",
        f"| teacher (UniTraT) | {_acc(report, 'test', 'teacher')} |",
        f"| student (MultiTCNN, shipped) | {_acc(report, 'test', 'student')} |",
        f"| geometric baseline | {_acc(report, 'test', 'geometric')} |",
        "",
        f"Test label balance: {100 * test['teacher']['traversable_fraction']:.1f} % traversable.",
        "",
        *(baseline_section(baseline) if baseline else []),
        *calibration_lines(temperature, unseen),
        "## Speed",
        "",
        f"{bench['machine_line']}, {bench['threads']} threads, backend {bench['backend']}: "
        + ", ".join(f"{s} m map {bench['student_fps'][s]:.1f} fps" for s in ("10", "15", "20")),
        "",
        "## Reproduce",
        "",
        "The whole run: `mtrmap pipeline --preset release --out runs/release`. The test figures "
        "alone, on a dataset regenerated from the preset's seed:",
        "",
        "```bash",
        *dataset_commands(cfg),
        "mtrmap evaluate --model default --data data --split test",
        "```",
        "",
        "## Known limits",
        "",
        "- Trained on procedural terrain (and simulated lidar maps of it); vegetation, soft soil "
        "and the artefacts of real mapping pipelines beyond the simulated ones are not modelled.",
        f"- One robot ({robot['name']}): `mtrmap map`, `plan` and `navigate` refuse this model "
        "for another robot file unless told `--any-robot`. Another robot needs its own robot "
        "file and a retrain (`mtrmap pipeline --preset robot --robot robot.yaml`).",
        f"- Downhill labels follow the paper's rules: {_downhill_rule(robot)} counts as "
        "descending it (docs/guide/simulation.md, 'What makes downhill traversable').",
        f"- Resolution fixed at {res:g} m: resample other maps first.",
    ]
    return "\n".join(lines) + "\n"
