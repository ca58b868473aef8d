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
    with pytest.warns(RuntimeWarning, match=r"dropped 1 unreadable record\(s\) at line\(s\)"):
        study = _reopen(tmp_path)
    assert glob.glob(path + ".damaged-*")
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) >= (3 if damage == "garbage" else 2)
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
