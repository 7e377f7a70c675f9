"""Every ``mtrmap …`` command the README and the guide show exists as shown: its subcommand and
each option it names, and, in a shell block (meant to be copied), the whole line parses.
Placeholders in capitals (MAP, RUN/teacher), ``…`` and optional ``[--opt X]`` parts of a
synopsis are read as the reader would: the options inside brackets must exist too."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from mtrmap.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs" / "guide").glob("*.md"))]
FENCE = re.compile(r"```(?:bash|sh|console|shell)\n(.*?)```", re.S)
INLINE = re.compile(r"`((?:\.venv/bin/)?mtrmap [^`]+)`")
PROGRAM = ("mtrmap", ".venv/bin/mtrmap")


def shown(page: Path) -> list[tuple[str, bool]]:
    """(command, in a shell block) for each ``mtrmap`` command on ``page``."""
    text = page.read_text()
    out = []
    for block in FENCE.findall(text):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.split(r"\s#\s", line)[0].strip()
            for part in re.split(r"&&|\|\||;", line):
                if part.strip().startswith(tuple(p + " " for p in PROGRAM)):
                    out.append((part.strip(), True))
    prose = FENCE.sub("", text).replace("\n", " ")
    out += [(cmd, False) for cmd in INLINE.findall(prose)]
    return out


def words_of(command: str) -> list[str]:
    return shlex.split(command.replace("…", " ").replace("...", " "))[1:]


def subparser(words: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The (sub)parser the leading words name, and the words after them."""
    parser = build_parser()
    i = 0
    while i < len(words):
        actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not actions or words[i] not in actions[0].choices:
            break
        parser, i = actions[0].choices[words[i]], i + 1
    return parser, words[i:]


CASES = [
    pytest.param(page, command, block, id=f"{page.name}: {command[:60]}")
    for page in PAGES
    for command, block in shown(page)
]


def test_the_pages_show_commands():
    assert len(CASES) > 50


@pytest.mark.parametrize(("page", "command", "block"), CASES)
def test_a_shown_command_exists_with_its_options(page, command, block):
    words = words_of(command)
    if words and words[0].isupper():  # "mtrmap CMD --help": a placeholder for any command
        return
    parser, rest = subparser(words)
    if words and not rest and parser.prog.endswith(" ".join(words)):  # a command's name alone
        return
    assert parser.prog != build_parser().prog or not words, f"no such command: {command!r}"
    if "--ros-args" in rest:  # what follows --ros-args is rclpy's
        rest = rest[: rest.index("--ros-args")]
    known = {s for a in parser._actions for s in a.option_strings}
    for word in rest:
        name = word.strip("[]|").split("=")[0]
        if name.startswith("--"):
            assert name in known, f"{command!r}: {parser.prog} has no {name}"
    if block:  # as a reader copies it: without the synopsis's optional [parts]
        required = subparser(words_of(re.sub(r"\[[^\]]*\]", " ", command)))[1]
        if "--ros-args" in required:
            required = required[: required.index("--ros-args")]
        try:
            parser.parse_args(required)
        except SystemExit as err:
            pytest.fail(f"{page.name}: {command!r} does not parse (exit {err.code})")


@pytest.mark.parametrize(
    "command",
    sorted({" ".join(subparser(words_of(c))[0].prog.split()[1:]) for _, c, _ in
            (p.values for p in CASES)} - {""}),  # fmt: skip
)
def test_each_shown_command_s_help_runs(command, capsys):
    from mtrmap.cli import main

    with pytest.raises(SystemExit) as err:
        main([*command.split(), "--help"])
    assert err.value.code == 0 and "usage:" in capsys.readouterr().out
