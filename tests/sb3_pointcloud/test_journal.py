"""The study's journal survives a torn or garbage record: the finished trials are kept, the damage is
dropped with a warning that names it, a copy of the damaged file stays, and nothing is appended
onto a partial line."""

import glob
import os
import shutil
import subprocess

import optuna
import pytest

from sb3_pointcloud.study import open_storage

optuna.logging.set_verbosity(optuna.logging.WARNING)


def _journal(tmp_path, n=3):
    storage = open_storage(None, str(tmp_path), 60, 300, 3)
    study = optuna.create_study(study_name="s", storage=storage)
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=n)
    return os.path.join(str(tmp_path), "journal.log")


def _reopen(tmp_path):
    return optuna.load_study(study_name="s", storage=open_storage(None, str(tmp_path), 60, 300, 3))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "cut_mid_record"])
def test_a_damaged_journal_keeps_its_finished_trials_and_stays_writable(tmp_path, damage):
    path = _journal(tmp_path)
    size = os.path.getsize(path)
    if damage == "truncate":  # `truncate -s -1`: the last record loses its newline
        os.truncate(path, size - 1)
    elif damage == "garbage":
        with open(path, "ab") as f:
            f.write(b'{"op_code": 5, "worker_id": \n')
    else:  # a write cut in the middle of its record
        os.truncate(path, size - 20)
    message = "missed its newline only" if damage == "truncate" else r"dropped 1 unreadable record\(s\) at line\(s\)"
    with pytest.warns(RuntimeWarning, match=message):
        study = _reopen(tmp_path)
    assert glob.glob(path + ".damaged-*")
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) >= (2 if damage == "cut_mid_record" else 3)  # a complete last record is kept
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=2)  # appends cleanly
    again = _reopen(tmp_path)  # no warning now: nothing is damaged
    assert len([t for t in again.trials if t.state == optuna.trial.TrialState.COMPLETE]) == len(complete) + 2
    with open(path, "rb") as f:
        assert f.read().endswith(b"\n")


def test_an_intact_journal_is_left_alone(tmp_path, recwarn):
    path = _journal(tmp_path, n=2)
    before = open(path, "rb").read()
    _reopen(tmp_path)
    assert open(path, "rb").read() == before and not glob.glob(path + ".damaged-*")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


@pytest.fixture
def tiny_disk(tmp_path):
    """A 256 KiB tmpfs (root only); skipped with the reason where it cannot be mounted."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a full-disk test needs root to mount a small tmpfs")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", str(mount)], check=False)


def test_a_disk_filled_during_an_append_loses_no_finished_trial(tiny_disk):
    path = _journal(tiny_disk, n=3)
    filler = tiny_disk / "filler"
    with open(filler, "wb", buffering=0) as f:  # fill the disk to the last byte
        try:
            while True:
                f.write(b"\0" * 4096)
                f.flush()
        except OSError:
            pass
        try:
            while True:
                f.write(b"\0")
                f.flush()
        except OSError:
            pass
    study = optuna.load_study(study_name="s", storage=open_storage(None, str(tiny_disk), 60, 300, 3))
    with pytest.raises((OSError, AssertionError)):  # ENOSPC, or Optuna's own assertion while it fails the trial
        study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=5)
    os.remove(filler)  # space again; the journal may now end in a partial record
    study = _reopen(tiny_disk)
    assert len([t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]) >= 3
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=1)
    assert _reopen(tiny_disk).trials[-1].state == optuna.trial.TrialState.COMPLETE
    assert open(path, "rb").read().endswith(b"\n")


def _lines(path):
    with open(path, "rb") as f:
        return f.read().split(b"\n")[:-1]


def _write(path, lines, newline=True):
    with open(path, "wb") as f:
        f.write(b"\n".join(lines) + (b"\n" if newline else b""))


def _complete(tmp_path):
    return [t.number for t in _reopen(tmp_path).trials if t.state == optuna.trial.TrialState.COMPLETE]


def test_a_finished_record_missing_only_its_newline_is_kept(tmp_path):
    """It used to be dropped: the last trial's "finished" record, and with it the finished trial."""
    path = _journal(tmp_path, n=1)
    _write(path, _lines(path), newline=False)
    with pytest.warns(RuntimeWarning, match="missed its newline only"):
        assert _complete(tmp_path) == [0]
    assert open(path, "rb").read().endswith(b"\n")


@pytest.mark.parametrize("junk", [b"{}", b"[1, 2]", b'"text"', b"42", b'{"op_code": 99, "worker_id": "w"}',
                                  b'{"op_code": "4", "worker_id": "w"}'])
def test_json_that_is_no_record_is_dropped_anywhere_and_no_trial_is_lost(tmp_path, junk):
    path = _journal(tmp_path, n=4)
    lines = _lines(path)
    _write(path, lines[:3] + [junk] + lines[3:])  # in the middle, before most trials' records
    with pytest.warns(RuntimeWarning, match=r"dropped 1 unreadable record\(s\) at line\(s\) \[4\]"):
        assert _complete(tmp_path) == [0, 1, 2, 3]


def _create_trial_lines(path):
    import json

    return [i for i, line in enumerate(_lines(path)) if json.loads(line)["op_code"] == 4]


@pytest.mark.parametrize("garble", ["cut", "bytes"])
def test_a_garbled_record_in_the_middle_is_refused_with_its_line_and_nothing_changes(tmp_path, garble):
    """Dropping a garbled trial creation renumbered every later trial: 3 of 4 finished trials vanished."""
    path = _journal(tmp_path, n=4)
    lines = _lines(path)
    i = _create_trial_lines(path)[1]
    lines[i] = lines[i][:25] if garble == "cut" else b"\x00\xff garbage \x13"
    _write(path, lines)
    before = open(path, "rb").read()
    with pytest.raises(ValueError, match=f"line {i + 1}: not JSON.*Nothing was changed"):
        _reopen(tmp_path)
    assert open(path, "rb").read() == before and not glob.glob(path + ".damaged-*")


@pytest.mark.parametrize("bad, message", [
    (b'{"op_code": 4, "worker_id": "w"}', "a record Optuna cannot replay \\(KeyError"),  # a creation without its study
    (b'{"op_code": 4}', "an Optuna record without its worker_id"),
])
def test_a_record_optunas_replay_refuses_in_the_middle_is_refused(tmp_path, bad, message):
    path = _journal(tmp_path, n=3)
    lines = _lines(path)
    _write(path, lines[:4] + [bad] + lines[4:])
    with pytest.raises(ValueError, match="line 5: " + message):
        _reopen(tmp_path)


def test_a_read_only_journal_is_read_without_its_lock_and_a_needed_repair_is_refused(tmp_path, monkeypatch):
    from sb3_pointcloud.study import storage

    path = _journal(tmp_path, n=2)
    monkeypatch.setattr(storage.os, "access", lambda p, mode: mode != os.W_OK)  # a read-only disk, even for root

    def no_lock(self, *a, **k):
        raise PermissionError("read-only file system: the lock cannot be created")

    monkeypatch.setattr("optuna.storages.journal.JournalFileOpenLock.acquire", no_lock)
    assert _complete(tmp_path) == [0, 1]  # reported without taking the lock
    with open(path, "ab") as f:
        f.write(b'{"op_code": 5, "wor')
    with pytest.raises(ValueError, match="needs a repair .* but is read-only"):
        _reopen(tmp_path)


def test_train_optimize_repairs_its_journal_storage_first(tmp_path):
    from sb3_pointcloud.experiment import TrainConfig, prepare_storage

    path = _journal(tmp_path, n=2)
    with open(path, "ab") as f:
        f.write(b'{"op_code": 5, "wor')
    config = TrainConfig(zoo={"optimize_hyperparameters": True, "storage": path})
    with pytest.warns(RuntimeWarning, match="dropped 1 unreadable record"):
        prepare_storage(config)
    assert _complete(tmp_path) == [0, 1]
