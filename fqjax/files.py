"""Atomic file writes: a result file is either complete or absent, never half-written.

(Base layer: the standard library only; every layer above writes its files here.)
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path):
    """Yields a temporary path beside ``path``; renames it over ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)   # mkstemp makes 0600; results are for sharing
    try:
        yield Path(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


#: How result files are opened for writing; tests swap in a failing writer
#: (a full disk) to check that a failed write leaves no partial file.
_open = open


@contextlib.contextmanager
def atomic_open(path):
    """A text file handle on a temporary file that becomes ``path`` only if the
    block completes."""
    with atomic_path(path) as tmp, _open(tmp, "w") as f:
        yield f


def write_text(path, text: str):
    """Writes ``text`` to ``path`` atomically (complete or absent), making its folder."""
    with atomic_open(path) as f:
        f.write(text)


def write_json(path, obj):
    """Writes ``obj`` to ``path`` as JSON (indented, keys sorted), atomically."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_csv(path, header, rows):
    lines = [",".join(header)]
    lines += [",".join(fmt(v) for v in row) for row in rows]
    write_text(path, "\n".join(lines) + "\n")


def fmt(v):
    """A CSV cell: floats to 6 significant digits, anything else as ``str``."""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
