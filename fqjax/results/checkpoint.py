"""Checkpoints of a run under way: ``fqjax.train(..., checkpoint=DIR)`` and
``fqjax train --out DIR``.

One file, ``DIR/checkpoint.npz``, written atomically (:func:`fqjax.files.atomic_path`:
a temporary file beside it, fsynced, renamed over it), so a kill, a full disk or a
failed write leaves the previous checkpoint whole and no partial file behind. It holds
a JSON header (format, version, fqjax version, the run's *fingerprint*, the blocks
done, and what the caller stores beside, e.g. the CLI's arguments) and arrays:

- ``stepping="lockstep"``: every trial so far (payoff, success, steps) and each
  learner's state at the end of the last block done, learner-first (so a resume may
  use other chunk sizes or devices); after the run's last block also that block's
  FCSs, so the best-FCS pick can run from the checkpoint.
- ``stepping="lanes"``: the device loop between two segments (its lanes, record and
  next queue slot, :mod:`fqjax.population.queue`), from which the segments go on; a
  resume needs the same devices and lanes.

The fingerprint is what must be equal to resume: the config, the env's spec, the
root key, the learner ids and params (digests), the stepping and its layout. A
resumed run is bit-identical to an uninterrupted one: each block (or segment) is a
pure function of the state before it, and a learner's random numbers depend only on
its key, trial and step (:mod:`fqjax.keys`).

Ctrl-C (:func:`deferred_interrupt`): the first one lets the current block (lanes: the
current segment) finish, saves a checkpoint and raises :class:`Interrupted`; a
second one stops at once (the last checkpoint stays).
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np

from fqjax import files
from fqjax.env.registry import resolve, spec
from fqjax.version import __version__

FORMAT = "fqjax-checkpoint"
VERSION = 1
FILE = "checkpoint.npz"
#: ``Checkpoint(every=None)``: save once this many seconds have passed since the last.
DEFAULT_SECONDS = 60.0


class CheckpointError(ValueError):
    """A checkpoint cannot be resumed: damaged, of another version, or of another run."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a checkpointed run: a checkpoint was saved; ``str()`` says how to
    resume."""


def as_json(x):
    """JSON's view of x (tuples become lists), as stored and compared."""
    return json.loads(json.dumps(x))


def _digest(tree) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(jax.device_get(tree)):
        a = np.ascontiguousarray(leaf)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def fingerprint(root, config, params_host, ids, env, stepping: str, layout=None,
                first_trial: int = 0) -> dict:
    """What a checkpoint's run and a resuming call must share (JSON)."""
    return as_json({"config": dataclasses.asdict(config), "env": spec(resolve(env)),
                   "key": np.asarray(root).tolist(), "learners": int(len(ids)),
                   "learner_ids": _digest(np.asarray(ids)), "params": _digest(params_host),
                   "stepping": stepping, "layout": layout, "first_trial": int(first_trial)})


def _differences(saved: dict, now: dict) -> list[str]:
    """The fields that differ, config and env fields named one by one."""
    out = []
    for name in sorted(set(saved) | set(now)):
        a, b = saved.get(name), now.get(name)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict) and name in ("config", "env", "layout"):
            out += [f"{name}.{k}: {a.get(k)!r} there, {b.get(k)!r} here"
                    for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        elif name in ("learner_ids", "params"):
            out.append(f"{name} (their digests differ)")
        else:
            out.append(f"{name}: {a!r} there, {b!r} here")
    return out


def read(folder):
    """(header, arrays) of ``folder``'s checkpoint, or None if it has none. Raises
    :class:`CheckpointError` for a damaged or foreign file."""
    path = Path(folder) / FILE
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        head = json.loads(bytes(data.pop("header")).decode())
    except Exception as err:   # truncated, foreign, no header: zipfile / json / key errors
        raise CheckpointError(f"checkpoint {path} is not readable ({type(err).__name__}: "
                              f"{err}); remove it to start the run over") from None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path}: not an fqjax checkpoint")
    if head.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path}: version {head.get('version')!r} is not "
                              f"supported (this fqjax reads {VERSION}); remove it to start over")
    return head, data


class Checkpoint:
    """Where and how often a run saves its checkpoint.

    Args:
      folder: the checkpoint's folder (made if missing); its file is ``FILE``.
      every: save after every ``every`` blocks; None (the default): after the first
        block that ends ``seconds`` or more after the last save (or the run's start),
        so that a save's cost (measured: 0.084 s for 10,000 chase-ball learners, 9%
        of a 0.92 s block; docs/tracking.md) stays a small share of any run; 0:
        only on Ctrl-C. Every run also saves after its last block.
      seconds: the interval of ``every=None``.
      extra: JSON the caller stores in the header (``fqjax train``: its arguments).
    """

    def __init__(self, folder, every: int | None = None, extra: dict | None = None,
                 seconds: float = DEFAULT_SECONDS):
        if every is not None and (isinstance(every, bool) or not isinstance(
                every, (int, np.integer)) or every < 0):
            raise ValueError(f"checkpoint_every must be None or a whole number >= 0, got "
                             f"{every!r}")
        if not (isinstance(seconds, (int, float)) and seconds >= 0):
            raise ValueError(f"seconds must be a number >= 0, got {seconds!r}")
        self.folder, self.extra = Path(folder), extra
        self.every = None if every is None else int(every)
        self.seconds, self._since = float(seconds), time.monotonic()
        self.path = self.folder / FILE
        self.fingerprint = None
        #: saves made, and their seconds (gathering the state included)
        self.writes, self.write_s = 0, 0.0
        self.resumed_blocks = 0              # blocks done when this run resumed

    def due(self, blocks_done: int, blocks: int) -> bool:
        """Whether to save once ``blocks_done`` of ``blocks`` are done."""
        if blocks_done == blocks:
            return True
        if self.every is None:
            return time.monotonic() - self._since >= self.seconds
        return self.every > 0 and blocks_done % self.every == 0

    def resume(self, fp: dict):
        """Binds the run's fingerprint; returns (blocks done, arrays) of a matching
        checkpoint, or None if the folder has none. Raises :class:`CheckpointError` if
        it holds another run's."""
        self.fingerprint, self._since = fp, time.monotonic()
        for stale in self.folder.glob(f".{FILE}.*"):   # a killed writer's temporary file
            stale.unlink(missing_ok=True)
        got = read(self.folder)
        if got is None:
            return None
        head, data = got
        diff = _differences(head.get("run", {}), fp)
        if diff:
            raise CheckpointError(
                f"checkpoint {self.path} is of another run; it differs in "
                + "; ".join(diff) + ". Resume with the run's own arguments, or remove "
                f"{self.path} (or use another folder) to start over")
        self.resumed_blocks = int(head["blocks_done"])
        return self.resumed_blocks, data

    def save(self, blocks_done: int, arrays) -> None:
        """Writes the checkpoint atomically; ``arrays``: a dict of arrays, or a function
        that gathers it (timed with the write: :attr:`write_s`). A failed write (a full
        disk) raises OSError naming the file; the previous checkpoint stays whole."""
        t0 = time.perf_counter()
        arrays = arrays() if callable(arrays) else arrays
        head = {"format": FORMAT, "version": VERSION, "fqjax": __version__,
                "run": self.fingerprint, "blocks_done": int(blocks_done), "extra": self.extra}
        arrays = dict(arrays, header=np.frombuffer(json.dumps(head).encode(), np.uint8))
        try:
            with files.atomic_path(self.path) as tmp:
                with files._open(tmp, "wb") as f:
                    np.savez(f, **arrays)
        except OSError as err:
            raise OSError(err.errno, f"fqjax: could not write the checkpoint {self.path} "
                          f"({os.strerror(err.errno) if err.errno else err}); the run can be "
                          "resumed from its last checkpoint once the cause is fixed") from err
        self.writes += 1
        self.write_s += time.perf_counter() - t0
        self._since = time.monotonic()

    def remove(self) -> None:
        """Deletes the checkpoint (``fqjax train`` once every output is written)."""
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def interrupted(self, blocks_done: int, blocks: int) -> Interrupted:
        return Interrupted(f"fqjax: interrupted; checkpoint saved after block {blocks_done} "
                           f"of {blocks} in {self.path}. Run the same command (or "
                           f"fqjax.train(..., checkpoint={str(self.folder)!r})) to resume")


def as_checkpoint(checkpoint, every: int | None) -> Checkpoint | None:
    """``train``'s ``checkpoint=`` argument (None, a folder or a :class:`Checkpoint`)."""
    if isinstance(checkpoint, Checkpoint) and every is not None:
        raise ValueError(f"checkpoint_every={every!r} with a fqjax.Checkpoint: give it as "
                         f"Checkpoint(folder, every={every!r})")
    if checkpoint is None and every is not None:
        raise ValueError(f"checkpoint_every={every!r} applies with checkpoint=FOLDER only")
    if checkpoint is None or isinstance(checkpoint, Checkpoint):
        return checkpoint
    if not isinstance(checkpoint, (str, os.PathLike)):
        raise TypeError(f"checkpoint must be a folder (str or path) or fqjax.Checkpoint, got "
                        f"{type(checkpoint).__name__}")
    return Checkpoint(checkpoint, every)


@contextlib.contextmanager
def deferred_interrupt(active: bool):
    """Yields ``stop()``: True once Ctrl-C was pressed. While active (and in the main
    thread), the first Ctrl-C only sets it and says so; a second one raises
    KeyboardInterrupt at once."""
    if not active or threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    hit = []
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        hit.append(signum)
        signal.signal(signal.SIGINT, previous)
        print("\nfqjax: Ctrl-C: saving a checkpoint once the current block is done "
              "(Ctrl-C again stops at once; the last checkpoint stays)", file=sys.stderr,
              flush=True)

    signal.signal(signal.SIGINT, handler)
    try:
        yield lambda: bool(hit)
    finally:
        signal.signal(signal.SIGINT, previous)
