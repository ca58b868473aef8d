"""The study's storage: a journal file (repaired on opening) or an RDB URL, heartbeats and retries."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import threading
import time

from ..io import atomic_write_bytes

JOURNAL_NAME = "journal.log"


def open_storage(url: str | None, study_dir: str, heartbeat: int, grace: int, max_retry: int):
    from optuna.storages import RDBStorage

    if url is None or url.endswith(".log"):
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock

        path = url or os.path.join(study_dir, JOURNAL_NAME)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        lock = JournalFileOpenLock(path)
        if os.path.exists(path):
            lock.acquire()
            try:
                repair_journal(path)
            finally:
                lock.release()
        return JournalStorage(JournalFileBackend(path, lock_obj=lock))
    if "://" not in url:
        raise ValueError(f"--storage must be a journal file (*.log) or a database URL such as postgresql://..., got {url!r}")
    return RDBStorage(url, heartbeat_interval=heartbeat, grace_period=grace,
                      heartbeat_stale_trial_callback=_retry(max_retry), engine_kwargs={"pool_pre_ping": True})


def repair_journal(path: str) -> list[int]:
    """Drop the records of an Optuna journal file that cannot be read, before anyone appends.

    A write cut short (a kill, a full disk) leaves a last line without its newline: Optuna skips
    it on reading, but the next append lands on the same line and turns it into garbage, after
    which every read fails. Here a torn last line and any line that is not JSON are removed;
    the damaged file is kept beside it (``<path>.damaged-<ns>``) and a warning names the lines.
    Call it under the journal's lock. Returns the 1-based numbers of the dropped lines.
    """
    import warnings

    with open(path, "rb") as f:
        raw = f.read()
    lines = raw.split(b"\n")
    torn = lines.pop()  # b"" when the file ends with a newline
    bad = [i + 1 for i, line in enumerate(lines) if not _is_json(line)]
    if not torn and not bad:
        return []
    backup = f"{path}.damaged-{time.time_ns()}"
    shutil.copy2(path, backup)
    keep = [line for i, line in enumerate(lines) if i + 1 not in bad]
    dropped = bad + ([len(lines) + 1] if torn else [])
    atomic_write_bytes(path, b"".join(line + b"\n" for line in keep))
    warnings.warn(f"journal {path}: dropped {len(dropped)} unreadable record(s) at line(s) {dropped} "
                  f"({'a torn last line, ' if torn else ''}{len(bad)} not JSON); the damaged file is kept as {backup}",
                  RuntimeWarning, stacklevel=2)
    return dropped


def _is_json(line: bytes) -> bool:
    try:
        json.loads(line)
        return True
    except ValueError:
        return False


def _retry(max_retry: int):
    """Optuna's callback that queues a failed trial's parameters again (as a WAITING trial)."""
    import warnings

    from optuna.storages import RetryHeartbeatStaleTrialCallback

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "experimental": its interface is stable since Optuna 2.8
        return RetryHeartbeatStaleTrialCallback(max_retry=max_retry)


class FileHeartbeat:
    """The journal's stand-in for Optuna's RDB heartbeat: a file per running trial, touched
    every ``interval`` seconds by a thread, in ``<study-dir>/heartbeats/``."""

    def __init__(self, study_dir: str, trial_id: int, interval: int) -> None:
        self.path = os.path.join(study_dir, "heartbeats", str(trial_id))
        self.interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def _beat(self) -> None:
        while True:
            with open(self.path, "a"):
                os.utime(self.path)
            if self._stop.wait(self.interval):
                return

    def __enter__(self):
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.path)


def fail_stale_journal_trials(study, study_dir: str, grace: int, max_retry: int) -> list[int]:
    """Fail the running trials whose heartbeat file is older than ``grace`` seconds (or absent
    for longer than that since the trial started), and queue their grid points again."""
    from optuna.trial import TrialState

    failed = []
    now = time.time()
    retry = _retry(max_retry)
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        beat = os.path.join(study_dir, "heartbeats", str(t._trial_id))
        last = os.path.getmtime(beat) if os.path.exists(beat) else (t.datetime_start.timestamp() if t.datetime_start else now)
        if now - last <= grace:
            continue
        try:
            if not study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL):
                continue
        except Exception:  # another worker failed it first
            continue
        failed.append(t.number)
        retry(study, study._storage.get_trial(t._trial_id))
        with contextlib.suppress(FileNotFoundError):
            os.remove(beat)
    return failed
