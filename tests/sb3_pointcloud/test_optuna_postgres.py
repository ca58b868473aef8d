"""Optuna search on an RDB storage: a real PostgreSQL server, started (and stopped) by the test.

The server binaries come from Debian's ``postgresql`` package (``.ci/run`` installs it); the
test skips, saying why, where they are absent. PostgreSQL refuses to run as root, so under
root the server runs as the ``postgres`` user.
"""

import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile

import pytest
from test_zoo import TINY  # tests/ directories are on sys.path (pytest prepend mode)


def _server_binaries():
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return os.path.dirname(found[-1])
    initdb = shutil.which("initdb")
    return os.path.dirname(initdb) if initdb else None


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_url():
    pytest.importorskip("psycopg", reason="psycopg (3) is not installed (pip install '.[postgres]')")
    bindir = _server_binaries()
    if bindir is None:
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not found; apt-get install postgresql")
    as_user = []
    root = tempfile.mkdtemp(prefix="sb3pc-pg-")
    if os.geteuid() == 0:
        import pwd

        try:
            pw = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no 'postgres' user to run the server as")
        as_user = ["runuser", "-u", "postgres", "--"]
        os.chmod(root, 0o755)
        os.chown(root, pw.pw_uid, pw.pw_gid)
    data, port = os.path.join(root, "data"), _free_port()

    def run(*cmd):
        subprocess.run([*as_user, *cmd], check=True, capture_output=True, timeout=120)

    run(os.path.join(bindir, "initdb"), "-D", data, "-U", "postgres", "--auth=trust")
    run(os.path.join(bindir, "pg_ctl"), "-D", data, "-w", "-l", os.path.join(root, "server.log"),
        "-o", f"-p {port} -k {root} -c listen_addresses=127.0.0.1", "start")
    try:
        run(os.path.join(bindir, "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", "optuna")
        yield f"postgresql://postgres@127.0.0.1:{port}/optuna"
    finally:
        subprocess.run([*as_user, os.path.join(bindir, "pg_ctl"), "-D", data, "-m", "immediate", "stop"],
                       capture_output=True, timeout=120)
        shutil.rmtree(root, ignore_errors=True)


@pytest.mark.slow
def test_two_workers_share_one_postgres_study(postgres_url, tmp_path):
    import optuna

    # Created up front, as for any shared study: concurrent first workers would race to
    # create the schema. The zoo then loads it (load_if_exists).
    optuna.create_study(study_name="pg", storage=postgres_url, direction="maximize")
    args = ["train", "--algo", "masked_dqn", *TINY, "-n", "120", "-optimize", "--n-trials", "1", "--n-jobs", "1",
            "--sampler", "random", "--pruner", "none", "--storage", postgres_url, "--study-name", "pg",
            "--eval-episodes", "1", "--n-evaluations", "1", "-params", "learning_starts:40", "buffer_size:1000",
            "--no-optim-plots"]
    procs = [subprocess.Popen([sys.executable, "-m", "sb3_pointcloud", *args, "--seed", str(i)], cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
    study = optuna.load_study(study_name="pg", storage=postgres_url)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 2, [t.state for t in study.trials]
    assert {"learning_rate", "n_steps", "arch", "target_update_interval"} <= set(done[0].params)


@pytest.mark.slow
def test_study_grid_on_postgres_with_two_workers(postgres_url, tmp_path):
    import optuna
    from test_study import _study

    optuna.storages.RDBStorage(postgres_url)  # the schema, once, before the workers race for it
    cmd = _study(tmp_path, "--storage", postgres_url, "--study-name", "grid", "--heartbeat", "2", "--grace-period", "10")
    procs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(2)]
    outs = []
    for p in procs:
        out, _ = p.communicate(timeout=600)
        assert p.returncode == 0, out[-3000:]
        outs.append(out[-3000:])
    study = optuna.load_study(study_name="grid", storage=postgres_url)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert sorted(t.params["arch"] for t in done) == ["Cs32h1", "Cs32h2"], ([t.state for t in study.trials], outs)
    assert all(len(t.user_attrs["finals"]) == 2 for t in done)


@pytest.mark.slow
def test_study_on_postgres_reruns_a_killed_workers_grid_point(postgres_url, tmp_path):
    """Optuna's RDB heartbeat fails the killed trial; its retry callback queues the point again."""
    import optuna
    from test_study import kill_mid_trial_and_rerun

    kill_mid_trial_and_rerun(tmp_path, "--storage", postgres_url, "--study-name", "killed",
                             load=lambda: optuna.load_study(study_name="killed", storage=postgres_url))


SECRET = "S3cret-Pw-4711"


def _with_password(url: str) -> str:
    return url.replace("postgresql://postgres@", f"postgresql://postgres:{SECRET}@")


def _grep_tree(root) -> list[str]:
    hits = []
    for folder, _, files in os.walk(root):
        for f in files:
            path = os.path.join(folder, f)
            if os.path.islink(path) or not os.path.isfile(path):  # the checkpoint link: its target is walked
                continue
            with open(path, "rb") as fh:
                if SECRET.encode() in fh.read():
                    hits.append(path)
    return hits


@pytest.mark.slow
def test_a_storage_password_is_written_nowhere(postgres_url, tmp_path):
    """The server trusts every login, so the password is only what a user would have typed: it
    must not reach a file, a pickle, the console or the database's attributes."""
    import optuna
    from test_study import _study

    url = _with_password(postgres_url)
    optuna.create_study(study_name="pw", storage=postgres_url, direction="maximize")
    zoo = ["train", "--algo", "masked_dqn", *TINY, "-n", "120", "-optimize", "--n-trials", "1", "--n-jobs", "1",
           "--sampler", "random", "--pruner", "none", "--storage", url, "--study-name", "pw", "--eval-episodes", "1",
           "--n-evaluations", "1", "-params", "learning_starts:40", "buffer_size:1000", "--no-optim-plots"]
    env = {k: v for k, v in os.environ.items() if k != "PGPASSWORD"}
    for cmd in ([sys.executable, "-m", "sb3_pointcloud", *zoo],
                _study(tmp_path, "--storage", url, "--study-name", "pwgrid")):
        done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
        assert done.returncode == 0, done.stderr[-3000:]
        assert SECRET not in done.stdout and SECRET not in done.stderr
    assert _grep_tree(tmp_path) == []
    for name in ("pw", "pwgrid"):
        study = optuna.load_study(study_name=name, storage=postgres_url)
        attrs = [study.user_attrs, *(t.user_attrs for t in study.trials), *(t.system_attrs for t in study.trials)]
        assert SECRET not in repr(attrs) and any(t.state.name == "COMPLETE" for t in study.trials)
