"""What a pipeline run cost: wall-clock seconds per stage, from a finished run folder.

    python benchmarks/run_cost.py RUN [--wall-s S] [--json docs/bench/robot_preset_cost.json]

``RUN/timings.json`` (written by ``mtrmap pipeline`` since it records stage times) gives the
stages directly. A run made before that is timed from its outputs' modification times: each
stage ends when its last output was written (terrain: the tiles; simulate: the dataset's
manifest; teacher: teacher/best; distill: student/best; evaluate: eval_test.json; bench:
bench.json; report: report.json) and starts where the one before ended, the first at
pipeline.yaml. ``--wall-s``: the whole run's wall clock as measured outside (e.g. by
/usr/bin/time), printed beside the sum.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mtrmap.hardware import machine_summary

ENDS = {
    "terrain": "tiles",
    "simulate": "data/manifest.json",
    "teacher": "teacher/best/checkpoint.json",
    "distill": "student/best/checkpoint.json",
    "evaluate": "eval_test.json",
    "bench": "bench.json",
    "report": "report.json",
}


def stage_seconds(run: Path) -> tuple[dict, str]:
    """({stage: seconds}, how they were measured)."""
    timings = run / "timings.json"
    if timings.is_file():
        return json.loads(timings.read_text()), "timings.json"
    start = (run / "pipeline.yaml").stat().st_mtime
    out = {}
    for stage, path in ENDS.items():
        target = run / path
        end = (
            max(p.stat().st_mtime for p in target.iterdir())
            if target.is_dir()
            else (target.stat().st_mtime)
        )
        out[stage] = round(end - start, 1)
        start = end
    return out, "output modification times"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--wall-s", type=float, help="the run's wall clock measured outside")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    stages, how = stage_seconds(args.run)
    total = sum(stages.values())
    record = {
        "run": str(args.run),
        "machine": machine_summary(),
        "measured_from": how,
        "stages_s": stages,
        "stages_min": {k: round(v / 60, 1) for k, v in stages.items()},
        "stages_total_min": round(total / 60, 1),
        "wall_min": None if args.wall_s is None else round(args.wall_s / 60, 1),
    }
    for stage, s in stages.items():
        print(f"{stage:<9} {s / 60:6.1f} min")
    print(f"{'total':<9} {total / 60:6.1f} min ({how}); machine: {record['machine']}")
    if args.wall_s is not None:
        print(f"wall clock, measured outside: {args.wall_s / 60:.1f} min")
    if args.json:
        args.json.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
