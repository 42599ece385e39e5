"""Where a run ran: the CPU and the library versions that a model's meta and a benchmark's
results.json record.

Training is bit-deterministic on one machine, but floats differ between CPUs, so a fixed seed
on another CPU trains another model (docs/benchmark.md, round 11: the same command trained
other models on an AMD EPYC VM than on an Intel Xeon VM, while evaluation gave the same
tables). The record says whether two runs of one command should be equal.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata
from typing import Any

#: the distributions whose versions decide a run's floats
PACKAGES = ("numpy", "scipy", "numba", "gymnasium", "torch", "stable-baselines3")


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


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def machine() -> dict[str, Any]:
    """The CPU model, core count, OS, architecture, Python and the PACKAGES' versions (None:
    not installed). No host name: a meta names no machine."""
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "system": platform.system(),
            "arch": platform.machine(), "python": platform.python_version(),
            "versions": {p: _version(p) for p in PACKAGES}}
