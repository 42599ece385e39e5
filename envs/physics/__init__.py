"""Train physics: parameters, the force model and the integrators.

Importing this package chooses numba's threading layer for the batched kernel (the
``parallel=True`` function that advances N trains) before any parallel function runs: TBB
(thread- and fork-safe, as fast as OpenMP), else numba's own `workqueue` (fork-safe), and
GNU OpenMP only last, because a process that forks after using it kills its children
("fork() called from a process already using GNU OpenMP"). The choice is made through
``NUMBA_THREADING_LAYER_PRIORITY``, so worker processes inherit it and the JIT cache
(``cache=True``) is unaffected; a user's own ``NUMBA_THREADING_LAYER`` or
``NUMBA_THREADING_LAYER_PRIORITY`` is kept.
"""

from __future__ import annotations

import ctypes
import os
import site
import sys
from pathlib import Path

import numba

FORK_SAFE_PRIORITY = "tbb workqueue omp"


def _preload_pip_tbb() -> bool:
    """Load the libtbb.so.12 of pip's `tbb` wheel, which lies in ``<prefix>/lib`` where the
    dynamic loader does not look, so that numba's TBB layer finds it. True if loaded."""
    if not sys.platform.startswith("linux"):
        return False
    for prefix in (sys.prefix, site.getuserbase()):
        lib = Path(prefix) / "lib" / "libtbb.so.12"
        if lib.is_file():
            try:
                ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
                return True
            except OSError:  # a broken install: numba falls back to workqueue
                return False
    return False


def use_fork_safe_threading_layer() -> None:
    """Prefer TBB, then workqueue, over GNU OpenMP, unless the user chose a layer."""
    if "NUMBA_THREADING_LAYER" in os.environ or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ:
        return
    _preload_pip_tbb()
    os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = FORK_SAFE_PRIORITY  # for numba's config reloads
    numba.config.THREADING_LAYER_PRIORITY = FORK_SAFE_PRIORITY.split()


use_fork_safe_threading_layer()
