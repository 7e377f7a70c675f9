"""The pipeline's final report: dataset statistics, Table I-style accuracy and speed, figures."""

from __future__ import annotations

import json
from pathlib import Path

from mtrmap.data.dataset import Dataset, describe
from mtrmap.evaluation.bench import format_bench
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.terrain.showcase import showcase_scene
from mtrmap.viz import plot_mtrmap, save_figure

PAPER = {"teacher": (89.24, 89.29), "student": (87.42, 87.53)}


def _row(name: str, val: dict, test: dict) -> str:
    v, t = val[name], test[name]
    paper = PAPER.get(name)
    ref = f"{paper[0]:.2f} / {paper[1]:.2f}" if paper else "–"
    return (
        f"| {name} | {100 * v['accuracy']:.2f} / {100 * t['accuracy']:.2f} | "
        f"{100 * v['balanced_accuracy']:.2f} / {100 * t['balanced_accuracy']:.2f} | {ref} |"
    )


def write_report(out: Path) -> dict:
    """Write report.md, report.json and figures/ from a pipeline run folder."""
    out = Path(out)
    val = json.loads((out / "eval_val.json").read_text())
    test = json.loads((out / "eval_test.json").read_text())
    bench = json.loads((out / "bench.json").read_text())
    ds = Dataset(out / "data")
    figures = _figures(out)
    lines = [
        f"# mtrmap pipeline report: {out.name}",
        "",
        "## Dataset",
        "",
        "```",
        describe(ds),
        "```",
        "",
        "## Accuracy (Table I style; val / test, %)",
        "",
        "| model | accuracy | balanced accuracy | paper accuracy |",
        "|---|---|---|---|",
        *[_row(n, val, test) for n in ("teacher", "student", "geometric")],
        "",
        f"Teacher -> student drop on test: "
        f"{100 * (test['teacher']['accuracy'] - test['student']['accuracy']):.2f} points "
        f"(paper: 1.76). Test label balance: {100 * test['teacher']['traversable_fraction']:.1f} % "
        "traversable.",
        "",
        "## Speed",
        "",
        f"`mtrmap bench` on {bench['machine_line']}, {bench['threads']} threads:",
        "",
        "```",
        format_bench(bench),
        "```",
        "",
        "## Figures",
        "",
        *[f"![{p.stem}](figures/{p.name})" for p in figures],
        "",
    ]
    report = {
        "val": val,
        "test": test,
        "bench": bench,
        "counts": ds.manifest["counts"],
        "figures": [f"figures/{p.name}" for p in figures],
    }
    atomic_write_bytes(out / "report.md", "\n".join(lines).encode())
    atomic_write_bytes(out / "report.json", (json.dumps(report, indent=2) + "\n").encode())
    return report


def _figures(out: Path) -> list[Path]:
    emap, _ = showcase_scene()
    mapper = MTrMapper.from_checkpoint(out / "student" / "best")
    path = out / "figures" / "showcase_mtrmap.png"
    save_figure(plot_mtrmap(mapper(emap), emap, title="showcase scene"), path)
    return [path]
