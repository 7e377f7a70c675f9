"""Commands that train and measure: train-teacher, distill, evaluate, encoding-stats, bench,
pipeline, ship."""

from __future__ import annotations

import argparse
from pathlib import Path

from mtrmap.cli.common import (
    COUNT,
    NATURAL,
    NON_NEGATIVE,
    POSITIVE,
    add_fill_holes_arg,
    add_map_reading_args,
    add_training_args,
    check_output_file,
    check_output_folder,
    load_map_from_args,
    resolve_model,
    stage_config,
)
from mtrmap.errors import MtrmapError
from mtrmap.models.checkpoint import read_meta


def cmd_train_teacher(args: argparse.Namespace) -> None:
    from mtrmap.train.teacher import TeacherConfig, train_teacher

    cfg = stage_config(TeacherConfig, "teacher", args)
    out = _start_run(args, cfg, "teacher_config.yaml")
    metrics = train_teacher(Path(args.data), out, cfg, device=args.device)
    print(f"best validation: {metrics}; checkpoints in {out}/best and {out}/last")


def cmd_distill(args: argparse.Namespace) -> None:
    from mtrmap.train.distill import StudentConfig, distill, require_teacher

    cfg = stage_config(StudentConfig, "student", args)
    require_teacher(Path(args.teacher))
    out = _start_run(args, cfg, "student_config.yaml")
    metrics = distill(Path(args.data), Path(args.teacher), out, cfg, device=args.device)
    print(f"best validation: {metrics}; checkpoints in {out}/best and {out}/last")


def _start_run(args: argparse.Namespace, cfg, config_name: str) -> Path:
    """The run folder, with the run's config saved in it, once the inputs are known to be
    usable (a dataset, a writable --out): a refused command leaves no folder behind."""
    from mtrmap.config import save_config
    from mtrmap.data import Dataset

    Dataset(args.data)
    check_output_folder(args.out, "--out")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / config_name)
    return out


def cmd_evaluate(args: argparse.Namespace) -> None:
    from mtrmap.evaluation.evaluate import evaluate, format_table

    check_output_file(args.json, "--json")
    check_output_file(args.plot, "--plot")
    if args.sensor:
        return _evaluate_sensor(args)
    if args.compare:
        raise MtrmapError("--compare scores other students on lidar maps: it needs --sensor")
    results = evaluate(
        resolve_model(args.model),
        args.data,
        args.split,
        args.device,
        args.json,
        args.precision,
        teacher=args.teacher,
        baseline_fit=args.baseline_fit,
        fill_holes_cells=args.fill_holes,
        plot=args.plot,
    )
    print(format_table(results))
    for path, what in ((args.json, "metrics"), (args.plot, "reliability diagram")):
        if path:
            print(f"{what} in {path}")


def _evaluate_sensor(args: argparse.Namespace) -> None:
    from mtrmap.evaluation.sensor_eval import (
        SensorEvalConfig,
        evaluate_sensor,
        format_sensor_table,
        student_kind,
    )

    if args.plot or args.teacher or args.baseline_fit:
        raise MtrmapError(
            "--sensor scores students and the baseline they carry; it takes no "
            "--plot, --teacher or --baseline-fit"
        )
    from mtrmap.robots import robot_for_model

    # --sensor's lidar, mounted where the model's robot file puts its own
    model = resolve_model(args.model)
    from mtrmap.sensing.lidar import robot_lidar

    lidar = robot_lidar(robot_for_model(read_meta(model), str(model)), args.sensor)
    students = {}
    for i, spec in enumerate([args.model, *args.compare]):
        path = resolve_model(spec)
        if read_meta(path).get("kind") != "student":
            raise MtrmapError(f"{spec}: --sensor scores students; this is not one")
        kind = student_kind(path)
        name = f"{'model' if i == 0 else f'compare{i}'} ({kind})"
        students[name] = (path, 0 if kind == "mask" else args.fill_holes)
    cfg = SensorEvalConfig(trajectories=args.trajectories, poses=args.poses, seed=args.seed)
    results = evaluate_sensor(students, args.data, lidar, cfg, args.split, args.json)
    print(format_sensor_table(results))
    if args.json:
        print(f"metrics in {args.json}")


def cmd_encoding_stats(args: argparse.Namespace) -> None:
    from mtrmap.data.dataset import Dataset
    from mtrmap.train.normalisation import estimate_normalisation

    mu, sigma = estimate_normalisation(Dataset(args.data), limit=args.samples)
    print(
        f"gradient encoding over {args.data} (train split): mu = {mu:.5f} m, sigma = {sigma:.5f} m"
    )
    print(f"use them with: model: {{grad_mu_m: {mu:.5f}, grad_sigma_m: {sigma:.5f}}}")


def cmd_bench(args: argparse.Namespace) -> None:
    from mtrmap.evaluation.bench import format_bench, run_bench

    check_output_file(args.json, "--json")
    results = run_bench(
        resolve_model(args.model),
        teacher=args.teacher,
        json_out=args.json,
        threads=args.threads,
        repeats=args.repeats,
        sides_m=tuple(args.sides),
        input_map=load_map_from_args(args.input, args) if args.input else None,
    )
    print(format_bench(results))


def cmd_pipeline(args: argparse.Namespace) -> None:
    from mtrmap.config import read_config_file
    from mtrmap.workflows.pipeline import pipeline_config, run_pipeline

    overrides = read_config_file(args.config) if args.config else None
    cfg = pipeline_config(args.preset, overrides, args.seed)
    robot = None
    if args.robot:
        from mtrmap.robots import load_robot
        from mtrmap.workflows.pipeline import with_robot

        robot = load_robot(args.robot)
        cfg = with_robot(cfg, robot)
    check_output_folder(args.out, "--out")
    report = run_pipeline(
        Path(args.out), cfg, device=args.device, workers=args.workers, robot=robot
    )
    test = report["test"]
    for name in ("teacher", "student", "geometric"):
        print(
            f"{name:<10} test accuracy {test[name]['accuracy']:.2%}, "
            f"balanced {test[name]['balanced_accuracy']:.2%}"
        )


def cmd_ship(args: argparse.Namespace) -> None:
    from mtrmap.workflows.release import ship

    if args.to:
        check_output_folder(args.to, "--to")
    target = ship(Path(args.run), Path(args.to) if args.to else None)
    print(f"models and MODEL_CARD.md -> {target}")


def cmd_behaviour(args: argparse.Namespace) -> None:
    import json

    from mtrmap.evaluation.behaviour import print_table, run_behaviour
    from mtrmap.fsutil import atomic_write_bytes
    from mtrmap.pretrained import pretrained_teacher

    check_output_file(args.json, "--json")
    student = resolve_model(args.model)
    teacher = None
    if args.teacher != "none":
        teacher = pretrained_teacher() if args.teacher == "default" else Path(args.teacher)
    result = run_behaviour(student, teacher, args.raised_paths)
    print_table(result)
    if args.json:
        atomic_write_bytes(args.json, (json.dumps(result, indent=1) + "\n").encode())
        print(f"-> {args.json}")


def add_parsers(sub) -> None:
    """Register this module's commands."""
    p = sub.add_parser(
        "train-teacher",
        help="train the UniTraT teacher on a dataset",
        description="Trains UniTraT on the uni-directional patches of a dataset "
        "(mtrmap simulate). Resumes from OUT/last after an interruption; keeps the "
        "best validation checkpoint in OUT/best. Runs under torchrun for DDP.",
    )
    p.add_argument("--out", required=True, help="run folder (checkpoints, logs)")
    add_training_args(p, "TeacherConfig")
    p.add_argument("--max-samples", dest="max_samples", type=COUNT, help="cap training samples")
    p.set_defaults(func=cmd_train_teacher)

    p = sub.add_parser(
        "distill",
        help="distil the teacher into the MultiTCNN student",
        description="Computes teacher soft labels for the training cells (cached, "
        "resumable) and trains MultiTCNN with a KL loss. Refuses to start without a "
        "trained teacher, or with one of another robot or cell size than the dataset's. "
        "With --unlabelled-ratio it also generates terrain nobody simulated, labelled by the "
        "teacher alone (OUT/unlabelled; the config's student.unlabelled section sets its "
        "kinds, seed and block sizes). Resumes from OUT/last; best validation in OUT/best.",
    )
    p.add_argument("--teacher", required=True, help="teacher checkpoint (e.g. RUN/best)")
    p.add_argument("--out", required=True, help="run folder")
    add_training_args(p, "StudentConfig")
    p.add_argument(
        "--unlabelled-ratio",
        dest="unlabelled_ratio",
        type=NON_NEGATIVE,
        metavar="R",
        help="add R unlabelled tiles per training tile of the dataset, labelled by the teacher "
        "(0 = none, the preset's default; they enter training only, never validation)",
    )
    p.set_defaults(func=cmd_distill)

    p = sub.add_parser(
        "evaluate",
        help="score a student and its teacher, with the geometric baseline",
        description="Scores the student (through its MTrMap of each tile, as mtrmap map makes "
        "it), its teacher and the geometric baseline on one split of any dataset. A model "
        "gives no value where its input terrain is unknown; the table shows each model's "
        "coverage, and every model is scored on the samples all of them cover: accuracy, "
        "balanced accuracy, precision/recall per class, expected calibration error (10 bins), "
        "accuracy per terrain type. --json adds the confusion matrix, per-heading accuracy "
        "and the reliability table. The baseline's thresholds are the ones shipped in the "
        "checkpoint (fitted on the model's training split) unless --baseline-fit is given.",
    )
    p.add_argument(
        "--model", required=True, help="student or teacher checkpoint (RUN/best), or default"
    )
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument(
        "--split", default="test", choices=("train", "val", "test"), help="split to score"
    )
    p.add_argument(
        "--teacher", help="the student's teacher (default: the one beside it, if it is its own)"
    )
    p.add_argument(
        "--baseline-fit",
        dest="baseline_fit",
        metavar="DATA",
        help="refit the geometric baseline on DATA's train split (cached in ~/.cache/mtrmap)",
    )
    add_fill_holes_arg(p)
    p.add_argument("--json", help="write the metrics here")
    p.add_argument("--plot", metavar="FILE.png", help="draw a reliability diagram here")
    p.add_argument(
        "--precision",
        choices=("fp32", "bf16"),
        default="fp32",
        help="student: score with bf16 convolutions (the fast mapping path)",
    )
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, ...")
    sensing = p.add_argument_group(
        "lidar maps",
        "--sensor scores on the maps a robot's lidar makes of the split's tiles instead: each "
        "tile scanned from --trajectories random trajectories of --poses poses; coverage, "
        "accuracy, balanced accuracy and false-traversable rate on the samples whose "
        "footprint was at least half observed, beside each student's scores on the clean "
        "tiles. Clean-map students get --fill-holes, as does the geometric baseline.",
    )
    sensing.add_argument(
        "--sensor",
        nargs="?",
        const="vlp16",
        metavar="PRESET|FILE",
        help="lidar preset (vlp16 when given alone, os1-32) or a YAML/JSON of SpinningLidar fields",
    )
    sensing.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="CKPT",
        help="another student to score on the same lidar maps (repeatable; default = shipped)",
    )
    sensing.add_argument("--trajectories", type=COUNT, default=3, help="per tile (3)")
    sensing.add_argument("--poses", type=COUNT, default=20, help="per trajectory (20)")
    sensing.add_argument("--seed", type=NATURAL, default=0, help="trajectory and noise seed (0)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "encoding-stats",
        help="re-estimate the gradient-encoding normalisation",
        description="Estimates mu and sigma of the 8 neighbour differences over "
        "the training patches of a dataset and prints them (the paper uses mu = 0, sigma = "
        "6.41 cm), for a --config of the networks' encoding.",
    )
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--samples", type=COUNT, default=20000, help="patches to use")
    p.set_defaults(func=cmd_encoding_stats)

    p = sub.add_parser(
        "bench",
        help="measure MTrMap generation and patch classification speed",
        description="Maps per second, end to end, for 10, 15 and 20 m maps (250, 375, 500 "
        "cells at 4 cm), clean and as a lidar at the centre sees them (about half unknown), with "
        "PyTorch fp32 / bf16 and ONNX Runtime fp32, each with its share of the machine's "
        "measured fp32 peak; the sliding-window teacher (timed on 24 x 24 cells, scaled by the "
        "cells it classifies); patch rates in cell-headings per second; CPU ISA; peak memory. "
        "Medians of --repeats runs after a warm-up.",
    )
    p.add_argument("--model", default="default", help="student checkpoint, or default")
    p.add_argument("--teacher", help="teacher checkpoint (default: the student's shipped teacher)")
    p.add_argument("--json", help="write results here")
    p.add_argument("--threads", type=NATURAL, default=0, help="CPU threads (0 = all cores)")
    p.add_argument("--repeats", type=COUNT, default=10, help="timed runs per rate (median)")
    p.add_argument(
        "--sides",
        type=POSITIVE,
        nargs="+",
        default=[10, 15, 20],
        metavar="M",
        help="square map sides in metres (default 10 15 20)",
    )
    p.add_argument(
        "--input",
        help="time this elevation map instead (any format mtrmap reads; the options below "
        "say what a format lacks, --resample 0.04 brings it to the model's cells)",
    )
    add_map_reading_args(p)
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser(
        "pipeline",
        help="terrain -> simulate -> teacher -> distill -> evaluate -> bench -> report",
        description="Runs every stage into --out, skipping stages whose output exists and "
        "matches the config, so a killed run continues where it stopped. Writes OUT/report.md "
        "and OUT/report.json. Presets: tiny (minutes), release (the shipped model, one 2-core "
        "machine), paper (the paper's sizes, for a GPU or a Ray cluster).",
    )
    p.add_argument(
        "--preset",
        default="tiny",
        help="tiny (default), release, robot (a new robot in one sitting on 2 cores) or paper",
    )
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument(
        "--config",
        help="YAML overriding any stage's fields, e.g. a robot: {simulate: {sim: {robot: {...}}}}",
    )
    p.add_argument("--seed", type=NATURAL, help="root seed of every stage (default 0)")
    p.add_argument(
        "--robot",
        metavar="FILE",
        help="train for this robot file (mtrmap robot import) instead of the Hunter SE: it "
        "is simulated and labelled (size-scaled lateral and displacement limits), kept in the "
        "run and recorded in the models, which mtrmap map, plan and navigate then check",
    )
    p.add_argument(
        "--workers", type=NATURAL, default=0, help="processes for terrain and simulation"
    )
    p.add_argument("--device", default="cpu", help="training device (cpu, cuda, ...)")
    p.set_defaults(func=cmd_pipeline)

    p = sub.add_parser(
        "ship",
        help="package a pipeline run's models with a model card",
        description="Copies RUN/teacher/best and RUN/student/best (weights and metadata, no "
        "optimiser state) and writes MODEL_CARD.md from RUN/report.json.",
    )
    p.add_argument("--run", required=True, help="pipeline run folder")
    p.add_argument("--to", help="target folder (default: the package's pretrained/)")
    p.set_defaults(func=cmd_ship)

    p = sub.add_parser(
        "behaviour",
        help="the model against the simulation on purpose-built scenes, heading by heading",
        description="Drives the centre cell of each purpose-built scene (flat ground, walls, "
        "slopes around the climbing limit, steps, raised paths 0.68-1.0 m wide) in MuJoCo at "
        "the 8 headings with the student's robot, classifies it with the student (and the "
        "teacher), and prints the simulated labels, each model's P(traversable) and how many "
        "scene-headings each gets right: the check to run on a model retrained for another "
        "robot. --json writes the table.",
    )
    p.add_argument("--model", default="default", help="student checkpoint, or default (shipped)")
    p.add_argument(
        "--teacher", default="none", help="teacher checkpoint, default (shipped) or none"
    )
    p.add_argument("--raised-paths", action="store_true", help="raised paths 0.3-1 m high instead")
    p.add_argument("--json", help="write the table here")
    p.set_defaults(func=cmd_behaviour)
