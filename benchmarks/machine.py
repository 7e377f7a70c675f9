"""Machine facts printed beside every benchmark number."""

from __future__ import annotations

import platform

import numpy as np

from mtrmap.hardware import machine_line


def machine_summary() -> str:
    """CPU model, core count and ISA, Python and numpy versions, on one line."""
    return f"{machine_line()}, Python {platform.python_version()}, numpy {np.__version__}"
