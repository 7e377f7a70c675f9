"""The shipped (or any) model against the simulation on purpose-built scenes, heading by heading:
``mtrmap behaviour`` (:mod:`mtrmap.evaluation.behaviour`), with the shipped teacher beside the
student and the machine printed, as the release measures it.

    python benchmarks/behaviour.py [--model STUDENT] [--teacher TEACHER] [--json OUT]
    python benchmarks/behaviour.py --raised-paths [...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mtrmap.evaluation.behaviour import print_table, run_behaviour
from mtrmap.hardware import machine_summary
from mtrmap.pretrained import pretrained_student, pretrained_teacher


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--model", help="student checkpoint (default: the shipped one)")
    parser.add_argument("--teacher", help="teacher checkpoint (default: the shipped one)")
    parser.add_argument("--json", help="also write the table here")
    parser.add_argument(
        "--raised-paths", action="store_true", help="the raised paths up to 1 m high instead"
    )
    args = parser.parse_args()
    student = Path(args.model) if args.model else pretrained_student()
    teacher = Path(args.teacher) if args.teacher else pretrained_teacher()
    result = run_behaviour(student, teacher, args.raised_paths)
    print_table(result)
    print(f"({student}, {teacher})\nmachine: {machine_summary()}")
    if args.json:
        Path(args.json).write_text(json.dumps(result))


if __name__ == "__main__":
    main()
