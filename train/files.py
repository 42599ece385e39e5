"""Atomic file output: every report, table, figure and model is written to a temporary
file in the target folder and moved into place with os.replace, so nothing is half-written."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path
from typing import Any


def default_mode() -> int:
    """The permission bits a plain new file gets under the current umask."""
    um = os.umask(0)
    os.umask(um)
    return 0o666 & ~um


def atomic_write(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write `data` to `path` via a temp file in the same folder and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.chmod(tmp, default_mode())  # mkstemp makes 0600 files
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_savefig(fig: Any, path: str | os.PathLike, **kw: Any) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", **kw)
    return atomic_write(path, buf.getvalue())
