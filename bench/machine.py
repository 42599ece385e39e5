"""The machine and date line every bench script prints first, so a figure copied into the
docs carries where and when it was measured."""

from __future__ import annotations

import platform
from datetime import date

from train.provenance import machine


def header() -> str:
    m = machine()  # what a model's meta and a benchmark's results.json record
    return (f"measured on {platform.node()}: {m['cpu']}, {m['cores']} cores, "
            f"Python {m['python']}, {date.today().isoformat()}")
