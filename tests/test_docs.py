"""The documentation: the site builds with warnings as errors, the README stays a user's, and
every figure the README, the guide, the model card or an experiment page quotes from a
benchmark agrees with the committed JSON it links to.

A quoted figure is a Markdown link to its output with the JSON key path as its title
(docs/design.md, "Documentation")::

    [89.48 %](docs/bench/eval_test_v05.json "student/accuracy")
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README_MAX_LINES = 300
# [text](path.json "key/path"): the figure, the file, the key path.
FIGURE = re.compile(r"\[([^\]\n]+)\]\(([^)\s]+\.json)\s+\"([^\"\n]+)\"\)")
NUMBER = re.compile(r"[-+−]?\d[\d,]*(?:\.\d+)?")


def doc_pages() -> list[Path]:
    """Every Markdown page a user or researcher reads: README, CHANGELOG, docs/**."""
    pages = [REPO / "README.md", REPO / "CHANGELOG.md", *sorted((REPO / "docs").rglob("*.md"))]
    return [p for p in pages if p.is_file()]


def lookup(data, key_path: str):
    """The value at ``a/b/0/c`` in parsed JSON (dict keys, list indices)."""
    for part in key_path.split("/"):
        data = data[int(part)] if isinstance(data, list) else data[part]
    return data


def shown_number(text: str) -> tuple[float, int]:
    """(value, decimals) of the one number in a figure's link text ('89.48 %' -> (89.48, 2))."""
    numbers = NUMBER.findall(text)
    if len(numbers) != 1:
        raise ValueError(f"a quoted figure holds one number, {text!r} holds {len(numbers)}")
    digits = numbers[0].replace(",", "").replace("−", "-")
    decimals = len(digits.split(".")[1]) if "." in digits else 0
    return float(digits), decimals


def figure_agrees(text: str, value) -> bool:
    """The shown number is the value, or 100 x the value, at the shown decimals."""
    shown, decimals = shown_number(text)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    tol = 0.5 * 10.0**-decimals + 1e-9
    return any(math.isclose(shown, v, abs_tol=tol) for v in (value, 100 * value))


def quoted_figures(page: Path):
    """(line number, text, json file, key path) of every quoted figure on ``page``."""
    for n, line in enumerate(page.read_text().splitlines(), 1):
        for m in FIGURE.finditer(line):
            yield n, m.group(1), (page.parent / m.group(2)).resolve(), m.group(3)


def test_every_quoted_figure_agrees_with_its_committed_json():
    wrong, checked = [], 0
    cache: dict[Path, object] = {}
    for page in doc_pages():
        for n, text, path, key in quoted_figures(page):
            where = f"{page.relative_to(REPO)}:{n} [{text}]({path.name} {key!r})"
            if not path.is_file():
                wrong.append(f"{where}: no such file")
                continue
            data = cache.setdefault(path, json.loads(path.read_text()))
            try:
                value = lookup(data, key)
            except (KeyError, IndexError, ValueError, TypeError):
                wrong.append(f"{where}: no key {key!r}")
                continue
            if not figure_agrees(text, value):
                wrong.append(f"{where}: the JSON says {value!r}")
            checked += 1
    assert not wrong, "\n".join(wrong)
    assert checked >= 20  # the README's table, the card and the experiment pages quote figures


@pytest.mark.parametrize(
    ("text", "value", "ok"),
    [
        ("89.48 %", 0.8948165, True),
        ("89.48 %", 89.4817, True),
        ("89.5 %", 0.8948165, True),
        ("89.47 %", 0.8948165, False),
        ("x1.07", 1.07, True),
        ("6 fps", 6.2, True),
        ("6 fps", 6.6, False),
        ("+3.5", 3.54, True),
        ("46,880 samples", 46880, True),
        ("12.45 %", "12.45", False),
    ],
)
def test_a_figure_matches_at_its_shown_decimals_only(text, value, ok):
    assert figure_agrees(text, value) is ok


def test_the_readme_is_a_users_and_short():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, len(lines)
    top = "\n".join(lines[:12])
    for command in ("mtrmap demo", "pytest"):  # the two set-up commands stay at the top
        assert command in top


def test_docstrings_cite_the_design_document_that_exists():
    """'docs/design.md §N' in the code names a section the document has."""
    design = (REPO / "docs" / "design.md").read_text()
    sections = set(re.findall(r"^##\s+(\d+)\.", design, flags=re.M))
    cited = set()
    for path in (REPO / "src").rglob("*.py"):
        text = path.read_text()
        assert "DESIGN §" not in text, f"{path}: cite docs/design.md, not DESIGN"
        for group in re.findall(r"docs/design\.md\s+((?:§\d+[–-]?)+(?:,\s*§\d+)*)", text):
            cited |= set(re.findall(r"\d+", group))
    assert cited and cited <= sections, sorted(cited - sections)


def test_the_docs_site_builds_with_warnings_as_errors(tmp_path):
    """``mkdocs build --strict`` (the ``dev`` extra installs MkDocs): a broken link, a page
    missing from the nav, a bad anchor or a docstring the API reference cannot render fails
    the build."""
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert run.returncode == 0, run.stderr[-4000:]
    assert (tmp_path / "api" / "index.html").is_file()
