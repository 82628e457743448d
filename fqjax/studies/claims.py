"""Configurations handed out exactly once to the processes that share one Optuna study.

A search of ``trials`` configurations numbers them k = 0 .. trials - 1; batch b holds
k = b * batch .. (b + 1) * batch - 1. Configuration k is suggested by the study's
sampler seeded with (seed, k), and whichever Optuna trial carries k (user attribute
``fqjax.k``) evaluates it. The invariant: of the trials that carry one k and are not
failed, the lowest-numbered one owns k; any other that finds an owner below it right
after being claimed fails itself as a duplicate before anything runs. So each k is
evaluated once, however the processes interleave.

A trial is RUNNING while its process evaluates it. A process that is gone (SIGKILL, a
lost host) leaves its trials RUNNING; the next claim fails them and queues each again
as a WAITING trial with the same params and the same k (Optuna's queue hands a WAITING
trial to one process only). Gone means: the owner's lock file in ``DIR/locks`` can be
locked (the kernel drops a dead process's lock at once), or, for a process of another
host that shares only the storage, its Optuna heartbeat is older than ``GRACE_S``.

With the embedded SQLite storage every process works in the same folder, and claims
(recovery, queue pops, asks) run one at a time under ``DIR/locks/claim.lock``: SQLite
has no row locks, so the file lock is what makes a pop or a fail happen once. A server
database (PostgreSQL, MySQL) locks the rows itself.
"""
from __future__ import annotations

import contextlib
import os
import secrets
import socket
import threading
from pathlib import Path

import numpy as np

try:
    import fcntl
except ImportError:  # pragma: no cover  (not POSIX)
    fcntl = None

K = "fqjax.k"                 # the configuration index
OWNER = "fqjax.owner"         # the claiming process's token
RETRY_OF = "fqjax.retry_of"   # the trial number this one repeats
NOTE = "fqjax.note"           # why a trial failed
#: Seconds between the heartbeats of a server storage's trials, and after which a
#: trial without one is taken for its process's.
HEARTBEAT_S = 20
GRACE_S = 120


def seed_for(seed: int, k: int) -> int:
    """The sampler seed of configuration ``k``."""
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0])


def _flock(f, block=True) -> bool:
    if fcntl is None:  # pragma: no cover
        return True
    try:
        fcntl.flock(f, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    return True


class Owner:
    """This process, as its trials name it: a token and a lock file held until exit."""

    def __init__(self, folder):
        self.dir = Path(folder) / "locks"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.token = f"{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(4)}"
        with self.claim_lock():    # no one takes it for a dead one's before it is held
            self._file = open(self.dir / f"{self.token}.lock", "w")
            _flock(self._file)

    def alive(self, token):
        """True (alive), False (gone) or None (no lock file here: another host's)."""
        if token == self.token:
            return True
        try:
            fd = os.open(self.dir / f"{token}.lock", os.O_RDWR)
        except OSError:
            return None
        with os.fdopen(fd, "r+") as f:
            return not _flock(f, block=False)

    def gone(self):
        """The tokens of the lock files here whose processes are gone."""
        return [p.stem for p in self.dir.glob("*.lock")
                if p.stem not in ("claim", self.token) and self.alive(p.stem) is False]

    def forget(self, token):
        with contextlib.suppress(OSError):
            (self.dir / f"{token}.lock").unlink()

    def close(self):
        if not self._file.closed:
            self.forget(self.token)
            self._file.close()

    @contextlib.contextmanager
    def claim_lock(self):
        """Claims of the processes sharing this folder, one at a time."""
        with open(self.dir / "claim.lock", "a") as f:
            _flock(f)
            try:
                yield
            finally:
                if fcntl is not None:
                    fcntl.flock(f, fcntl.LOCK_UN)


def retry(study, trial, note):
    """Queues ``trial``'s configuration again (WAITING, same params, same k)."""
    import optuna
    study.add_trial(optuna.trial.create_trial(
        state=optuna.trial.TrialState.WAITING, params=trial.params,
        distributions=trial.distributions,
        user_attrs={K: trial.user_attrs[K], RETRY_OF: trial.number, NOTE: note}))


def heartbeat_stale(study, trial):
    """Optuna's callback for a trial whose heartbeat stopped (set on the storage):
    nothing to do here, :func:`recover` queues the configuration again."""


def _fail(study, trial, note) -> bool:
    """RUNNING -> FAIL with a note; False if another process finished it first."""
    import optuna
    from optuna.trial import TrialState
    try:
        study._storage.set_trial_user_attr(trial._trial_id, NOTE, note)
        return bool(study._storage.set_trial_state_values(trial._trial_id, TrialState.FAIL))
    except optuna.exceptions.UpdateFinishedTrialError:
        return False


def recover(study, owner: Owner, embedded: bool, trials: int):
    """Fails the RUNNING trials of processes that are gone, then queues again every
    configuration left with failed trials only (with the params of its first trial)."""
    import optuna
    from optuna.trial import TrialState
    if not embedded:
        optuna.storages.fail_stale_trials(study)
    gone = set(owner.gone())
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        token = t.user_attrs.get(OWNER)
        state = owner.alive(token) if token else None
        if state is True or (state is None and not embedded):
            continue    # alive; or another host's, whose heartbeat decides
        _fail(study, t, "its process was gone")
        if token:
            gone.add(token)
    for token in gone:
        owner.forget(token)
    live, first_failed = set(), {}
    for t in study.get_trials(deepcopy=False):
        k = t.user_attrs.get(K)
        if k is None or k >= trials:
            continue
        if t.state != TrialState.FAIL:
            live.add(k)
        elif not t.user_attrs.get(NOTE, "").startswith("duplicate"):
            first_failed.setdefault(k, t)
    for k, t in sorted(first_failed.items()):
        if k not in live:
            retry(study, t, f"queued again: the process of trial {t.number} was gone")


def _owner_below(study, trial_number: int, k: int) -> int | None:
    """The number of a live trial with configuration ``k`` below ``trial_number``."""
    from optuna.trial import TrialState
    for t in study.get_trials(deepcopy=False):
        if t.number < trial_number and t.user_attrs.get(K) == k and t.state != TrialState.FAIL:
            return t.number
    return None


def claim(study, owner: Owner, distributions, make_sampler, seed: int, trials: int,
          batch: int, embedded: bool, on_trial=None):
    """The next batch for this process: [(optuna.Trial, k)], empty when every
    configuration is claimed (finished, or running elsewhere). Queued configurations
    (retries) go first, with the rest of their batch's configurations that were
    never asked; else the lowest batch with configurations never asked.
    ``on_trial(trial)`` runs right after each ask (the heartbeat's start)."""
    with owner.claim_lock():
        while True:
            got, out = _claim_once(study, owner, distributions, make_sampler, seed, trials,
                                   batch, embedded, on_trial)
            if out or not got:     # something to run, or nothing left to claim
                return out


def _claim_once(study, owner, distributions, make_sampler, seed, trials, batch, embedded,
                on_trial):
    """(every trial asked, those to run): the asked ones less the duplicates."""
    from optuna.trial import TrialState
    recover(study, owner, embedded, trials)
    all_trials = study.get_trials(deepcopy=False)
    asked = {t.user_attrs[K] for t in all_trials if K in t.user_attrs}
    unasked = sorted(set(range(trials)) - asked)
    waiting = [t for t in all_trials if t.state == TrialState.WAITING]
    got = []

    def ask(k_hint, sampler_seed):
        study.sampler = make_sampler(sampler_seed)
        trial = study.ask(distributions)      # a queued trial comes with its params
        if on_trial:
            on_trial(trial)
        k = trial.user_attrs.get(K)
        if k is None and k_hint is None:      # not the queued trial hoped for
            _fail(study, trial, "unused: another process emptied the queue")
            return None
        if k is None:
            k = k_hint
            trial.set_user_attr(K, k)
        trial.set_user_attr(OWNER, owner.token)
        got.append((trial, k))
        return k

    for _ in range(min(len(waiting), batch)):
        if ask(None, seed) is None:
            break
    block = got[0][1] // batch if got else unasked[0] // batch if unasked else None
    if block is not None:
        todo = [k for k in unasked if k // batch == block]
        while todo and len(got) < batch:
            if ask(todo[0], seed_for(seed, todo[0])) == todo[0]:
                todo.pop(0)
    out = []
    for trial, k in got:
        below = _owner_below(study, trial.number, k)
        if below is not None:
            _fail(study, trial, f"duplicate of trial {below}")
        else:
            out.append((trial, k))
    return got, out


class Heartbeat:
    """Records the heartbeats of this process's running trials (server storages)."""

    def __init__(self, storage):
        self._storage = storage
        self._ids = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="fqjax-heartbeat")
        self._thread.start()

    def add(self, trial):
        with self._lock:
            self._ids.add(trial._trial_id)
        self._storage.record_heartbeat(trial._trial_id)

    def clear(self):
        with self._lock:
            self._ids.clear()

    def _run(self):
        while not self._stop.wait(HEARTBEAT_S):
            with self._lock:
                ids = list(self._ids)
            for i in ids:
                with contextlib.suppress(Exception):
                    self._storage.record_heartbeat(i)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)
