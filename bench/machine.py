"""The machine and date line every bench script prints first, so a figure copied into the
docs carries where and when it was measured."""

from __future__ import annotations

import os
import platform
from datetime import date


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else the platform's processor string."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def header() -> str:
    return (f"measured on {platform.node()}: {cpu_model()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, {date.today().isoformat()}")
