"""The machine and date line every bench script prints first, so a figure copied into the
docs carries where and when it was measured."""

from __future__ import annotations

import os
import platform
from datetime import date

from train.provenance import cpu_model


def header() -> str:
    return (f"measured on {platform.node()}: {cpu_model()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, {date.today().isoformat()}")
