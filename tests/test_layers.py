"""The package's layers (docs/design.md §11): every import, at module level or inside a
function, stays in its own unit or points to a lower rank; units of one rank never import each
other (mapping and train, sim and models), and the CLI is imported by nothing."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "mtrmap"

# Lowest first. A unit imports itself and units of a lower rank only.
RANKS = {
    "(root)": 0,  # grid, robot, labels, config, errors, fsutil, memory, hardware, workers
    "presets": 1,
    "pretrained": 1,
    "io": 1,
    "terrain": 1,
    "data": 1,
    "viz": 1,
    "robots": 1,
    "sim": 2,
    "models": 2,
    "sensing": 3,
    "train": 4,
    "mapping": 4,
    "plan": 5,
    "evaluation": 6,
    "navigation": 6,
    "workflows": 7,
    "ros2": 7,
    "cli": 8,
}


def unit(module: str) -> str:
    """The layer unit of ``mtrmap.x.y``: its subpackage, or (root) for top-level modules."""
    parts = module.split(".")
    if len(parts) > 1 and (SRC / parts[1]).is_dir():
        return parts[1]
    return "(root)"


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every mtrmap import in ``path``, however nested."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "mtrmap":
                out += [(node.lineno, f"mtrmap.{a.name}") for a in node.names]
            elif node.module.startswith("mtrmap."):
                out.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("mtrmap.")]
    return out


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    return ".".join(rel.parts).removesuffix(".__init__")


def test_every_unit_has_a_rank():
    units = {unit(module_name(p)) for p in SRC.rglob("*.py")}
    assert units == set(RANKS), sorted(units ^ set(RANKS))


def test_imports_point_down():
    upward = []
    for path in sorted(SRC.rglob("*.py")):
        here = unit(module_name(path))
        if module_name(path) == "mtrmap.__main__":
            continue  # python -m mtrmap: the CLI's entry point
        for line, target in imports(path):
            there = unit(target)
            if module_name(path) == "mtrmap" and there != "(root)":
                continue  # the public API's lazy names (mtrmap.__getattr__)
            if there != here and RANKS[there] >= RANKS[here]:
                upward.append(f"{path.relative_to(SRC)}:{line} {here} imports {target}")
    assert not upward, "\n".join(upward)


def test_the_layer_check_catches_an_upward_import(tmp_path):
    """The checker itself: an import of train from mapping is reported."""
    source = tmp_path / "m.py"
    source.write_text("def f():\n    from mtrmap.train.loop import Trainer\n")
    assert imports(source) == [(2, "mtrmap.train.loop")]
    assert RANKS[unit("mtrmap.train.loop")] >= RANKS[unit("mtrmap.mapping.rolling")]
