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
            prepare_journal(path, lock)
        return JournalStorage(JournalFileBackend(path, lock_obj=lock))
    if "://" not in url:
        raise ValueError(f"--storage must be a journal file (*.log) or a database URL such as postgresql://..., got {url!r}")
    return RDBStorage(url, heartbeat_interval=heartbeat, grace_period=grace,
                      heartbeat_stale_trial_callback=_retry(max_retry), engine_kwargs={"pool_pre_ping": True})


def prepare_journal(path: str, lock=None) -> list[int]:
    """Repair ``path`` under its lock before anyone reads or appends; a journal on a read-only disk
    (a finished study being reported) is only checked, without a lock. Returns the dropped lines."""
    if not os.access(os.path.dirname(os.path.abspath(path)), os.W_OK) or not os.access(path, os.W_OK):
        return repair_journal(path, write=False)
    if lock is None:
        from optuna.storages.journal import JournalFileOpenLock

        lock = JournalFileOpenLock(path)
    lock.acquire()
    try:
        return repair_journal(path)
    finally:
        lock.release()


def repair_journal(path: str, write: bool = True) -> list[int]:
    """Make an Optuna journal file readable again without losing a finished trial, or refuse.

    Checked line by line, as Optuna replays them: JSON, a record (an object with a known
    ``op_code`` and a ``worker_id``), and one that Optuna's own replay accepts in its place.

    - A last line that is a complete record and misses only its newline is kept (the newline added).
    - A torn last line (a write cut short: not JSON), or a last record the replay refuses, is
      dropped: nothing comes after it, and the trial it touched keeps its earlier records.
    - A line that is JSON but no record (``{}``, ``[1, 2]``, an unknown op) created nothing, so
      it is dropped wherever it is.
    - A line anywhere else that cannot be read, or a record the replay refuses, is refused with
      its line number and nothing is changed: dropping a trial's creation would renumber every
      later trial and lose them.

    The damaged file is kept beside it (``<path>.damaged-<ns>``), and a warning names the lines and
    the trials they touched. With ``write=False`` (a read-only journal) a needed repair is refused.
    Call it under the journal's lock. Returns the 1-based numbers of the dropped lines.
    """
    import warnings

    with open(path, "rb") as f:
        raw = f.read()
    lines = raw.split(b"\n")
    last = lines.pop()  # b"" when the file ends with a newline
    missing_newline = False
    if last:
        lines.append(last)
        missing_newline = True
    verdicts = _check_records(lines)
    drop, refuse, affected = [], [], set()
    for number, (kind, detail, trial) in verdicts.items():
        is_last = number == len(lines)
        if kind in ("torn", "refused") and is_last:  # the last write: nothing after it to renumber
            drop.append(number)
            affected.add(trial if trial is not None else "unknown")
        elif kind == "no record":
            drop.append(number)
        else:
            refuse.append(f"line {number}: {detail}")
    if refuse:
        raise ValueError(f"journal {path}: {'; '.join(refuse)}. Nothing was changed: dropping such a line could lose "
                         "the trials after it. Restore the journal from a copy, or remove the line by hand if you "
                         "accept losing what it recorded")
    if not drop and not missing_newline:
        return []
    if not write:
        raise ValueError(f"journal {path} needs a repair (line(s) {drop or [len(lines)]}) but is read-only: copy the "
                         "study folder somewhere writable and run the command there")
    backup = f"{path}.damaged-{time.time_ns()}"
    shutil.copy2(path, backup)
    keep = [line for i, line in enumerate(lines, start=1) if i not in drop]
    atomic_write_bytes(path, b"".join(line + b"\n" for line in keep))
    if drop:
        trials = sorted(affected, key=str)
        warnings.warn(f"journal {path}: dropped {len(drop)} unreadable record(s) at line(s) {drop}; trials affected: "
                      f"{len(trials)} {trials if trials else ''}(a torn write: its trial, if any, keeps its earlier "
                      f"records); the damaged file is kept as {backup}", RuntimeWarning, stacklevel=2)
    else:
        warnings.warn(f"journal {path}: its last record missed its newline only; kept, the newline added "
                      f"(the original is kept as {backup})", RuntimeWarning, stacklevel=2)
    return drop


def _check_records(lines: list[bytes]) -> dict[int, tuple[str, str, int | None]]:
    """Line number -> (kind, what is wrong, the trial id it names) for each line Optuna cannot replay:
    kind "torn" (not JSON), "no record" (JSON but no known op) or "refused" (Optuna's replay fails)."""
    import re

    from optuna.storages.journal._storage import JournalOperation, JournalStorageReplayResult

    replay = JournalStorageReplayResult("repair-")
    ops = {int(op) for op in JournalOperation}
    bad: dict[int, tuple[str, str, int | None]] = {}
    for number, line in enumerate(lines, start=1):
        try:
            record = json.loads(line)
        except ValueError:
            found = re.search(rb'"trial_id":\s*(\d+)', line)
            bad[number] = ("torn", "not JSON (a torn or garbled write)", int(found.group(1)) if found else None)
            continue
        if not isinstance(record, dict) or record.get("op_code") not in ops:
            bad[number] = ("no record", "JSON but not an Optuna record", None)
            continue
        if not isinstance(record.get("worker_id"), str):  # a known op, damaged: it may have created a trial
            bad[number] = ("refused", "an Optuna record without its worker_id", record.get("trial_id"))
            continue
        try:
            replay.apply_logs([record])
        except Exception as err:  # noqa: BLE001 - whatever Optuna's replay trips on
            bad[number] = ("refused", f"a record Optuna cannot replay ({type(err).__name__}: {err})",
                           record.get("trial_id"))
    return bad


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
