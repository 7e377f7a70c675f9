"""Machine facts printed beside every benchmark number."""

from __future__ import annotations

import os
import platform


def machine_summary() -> str:
    """CPU model, core count, Python and numpy versions, on one line."""
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"
    )
