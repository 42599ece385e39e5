"""The suite's settings: how many workers `-n auto` starts (pytest-xdist)."""

from __future__ import annotations

import os

#: at most this many test workers: each imports torch and the compiled model, and some tests
#: start process pools or Ray of their own
MAX_WORKERS = 4


def pytest_xdist_auto_num_workers(config) -> int:
    """`-n auto`: one worker per core, at most MAX_WORKERS."""
    return max(1, min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                      else (os.cpu_count() or 1), MAX_WORKERS))
