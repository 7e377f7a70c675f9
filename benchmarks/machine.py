"""Machine facts printed beside every benchmark number."""

from __future__ import annotations

import platform


def machine_summary() -> str:
    """CPU model, core count, Python and numpy versions, on one line."""
    import numpy as np

    from mtrmap.workflows.bench import machine

    return f"{machine()}, Python {platform.python_version()}, numpy {np.__version__}"
