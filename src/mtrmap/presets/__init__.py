"""Presets: YAML files that override the defaults of each stage, nothing more.

``tiny``: the whole pipeline in minutes on 2 cores (tests, CI). ``release``: what produced the
shipped model on one 2-core machine. ``robot``: the release recipe on a third of its data, a
new robot's model in one sitting on 2 cores. ``paper``: the paper's sizes and recipes (GPU /
cluster).
"""

from __future__ import annotations

from importlib import resources

import yaml

from mtrmap.errors import MtrmapError

NAMES = ("tiny", "release", "robot", "paper")


def load_preset(name: str) -> dict:
    """The preset's overrides, {stage: {field: value}}."""
    if name not in NAMES:
        raise MtrmapError(f"unknown preset {name!r}; presets: {', '.join(NAMES)}")
    text = resources.files(__package__).joinpath(f"{name}.yaml").read_text()
    return yaml.safe_load(text) or {}


def stage(name: str, section: str) -> dict:
    return load_preset(name).get(section, {})
