"""Past one machine: ``--scheduler`` runs the same per-bag function on a Dask distributed cluster
(jou_lib.pipeline.batch.dask_results). On a local cluster of 2 workers: the legs equal ``--jobs 1``'s,
a bag that fails is one line naming it, a worker that dies with a bag is one line naming the bag, an
unreachable scheduler is one line naming its address, and without dask only ``--scheduler`` is lost.
On a scheduler and a worker started as a deployment starts them (``dask scheduler``, ``dask worker``): a
bag the client finds but the worker cannot read (another folder, another user) is one line naming the
bag and the worker's address."""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
from pathlib import Path

import pytest

from _cli import one_error, run
from jou_lib.errors import JouError
from jou_lib.io.formats import read_legs
from jou_lib.pipeline import batch

pytest.importorskip("dask.distributed")

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "sim" / "uncertainty"


def test_the_legs_on_a_local_cluster_are_those_of_jobs(tmp_path, capsys):
    lists = [SIM / "straight.baglist", SIM / "vtheta_+0.1.baglist"]
    code, _, err = run(["extract", *lists, "--out", tmp_path / "d.csv", "--scheduler", "local:2"], capsys)
    assert code == 0, err
    code, _, err = run(["extract", *lists, "--out", tmp_path / "j.csv", "--jobs", "1"], capsys)
    assert code == 0, err
    assert (tmp_path / "d.csv").read_bytes() == (tmp_path / "j.csv").read_bytes()
    assert len(read_legs(tmp_path / "d.csv")) > 100


def test_a_bag_that_fails_is_one_line_naming_it(tmp_path, capsys):
    bag = ROOT / "data" / "imported" / "turtlebot2_vicon" / "trial_0.bag"  # not the thesis's topics
    one_error(*run(["extract", bag, "--out", tmp_path / "L.csv", "--scheduler", "local:1"], capsys)[::2],
              "trial_0.bag: /jackal_velocity_controller/odom", "topic missing from the bag")  # fmt: skip
    assert not (tmp_path / "L.csv").exists()


def test_an_unreachable_scheduler_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(batch, "SCHEDULER_TIMEOUT_S", 1.0)
    one_error(*run(["extract", SIM / "straight.baglist", "--out", tmp_path / "L.csv", "--scheduler", "tcp://127.0.0.1:1"],
                   capsys)[::2], "tcp://127.0.0.1:1", "cannot reach the Dask scheduler")  # fmt: skip
    assert not (tmp_path / "L.csv").exists()


def _dies_on(bag: str, doomed: str) -> str:
    """A per-bag function whose worker dies (no exception, no result) on the doomed bag."""
    if bag == doomed:
        os._exit(3)
    return bag


def test_a_worker_that_dies_is_one_error_naming_its_bag():
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with pytest.raises(JouError, match=r"^b\.bag: the Dask worker reading it died"):
            with batch.bag_results(_dies_on, [("a.bag", "b.bag"), ("b.bag", "b.bag")], [Path("a.bag"), Path("b.bag")],
                                   scheduler="local:2") as results:  # fmt: skip
                assert next(results) == "a.bag"
                next(results)


def test_a_bad_local_cluster_size_is_one_line(tmp_path, capsys):
    one_error(*run(["extract", SIM / "straight.baglist", "--out", tmp_path / "L.csv", "--scheduler", "local:0"], capsys)[::2],
              "--scheduler", "local:N needs a number of workers >= 1")  # fmt: skip


def test_without_dask_only_the_scheduler_is_lost(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if not installed: importing it fails
    one_error(*run(["extract", SIM / "straight.baglist", "--out", tmp_path / "L.csv", "--scheduler", "local:2"], capsys)[::2],
              "--scheduler", "needs dask.distributed")  # fmt: skip
    code, _, err = run(["extract", SIM / "straight.baglist", "--out", tmp_path / "L.csv", "--jobs", "1"], capsys)
    assert code == 0, err


def test_an_interrupt_while_tasks_are_queued_ends_the_command(tmp_path):
    """SIGINT while the local cluster's worker reads its first bags (the others queued): exit 130, one
    line, no output, and the cluster's processes gone."""
    import signal
    import subprocess
    import time

    out = tmp_path / "L.csv"
    argv = [sys.executable, "-m", "jou_lib", "extract", *map(str, sorted(SIM.glob("*.baglist"))), "--out", str(out),
            "--scheduler", "local:1"]  # fmt: skip
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    for _ in range(300):  # until the cluster's worker runs (the command's session holds 3 processes or more)
        if len(subprocess.run(["pgrep", "-s", str(p.pid)], capture_output=True, text=True).stdout.split()) >= 3:
            break
        time.sleep(0.05)
    time.sleep(0.5)  # the tasks are queued and the first bag is read
    assert p.poll() is None, "the command ended before the signal: nothing tested"
    os.kill(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    lines = err.strip().splitlines()
    assert p.returncode == 130 and lines[-1].startswith("jou: error: jou extract: interrupted by SIGINT"), err
    assert "Traceback" not in err and not out.exists()
    for _ in range(100):  # the cluster's processes end with it (a worker may take a moment to stop)
        left = subprocess.run(["pgrep", "-s", str(p.pid)], capture_output=True, text=True).stdout.split()
        if not left:
            break
        time.sleep(0.1)
    assert not left, f"processes of the command still running 10 s after it ended: {left}"


@contextlib.contextmanager
def _cluster(tmp_path: Path, worker_dir: Path, user: int | None = None):
    """A scheduler and one worker as a deployment starts them (``dask scheduler``, ``dask worker``), the
    worker in its own folder (and as the user ``user``; without a nanny, which another user could not
    spawn from this Python): the scheduler's address."""
    import json
    import signal
    import subprocess
    import time
    import warnings

    from dask.distributed import Client

    dask_cli = str(Path(sys.executable).parent / "dask")
    if not os.access(dask_cli, os.X_OK):
        pytest.skip("no dask command next to this Python")
    sf = tmp_path / "scheduler.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT))  # the worker imports jou_lib wherever it runs
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "start_new_session": True, "env": env}
    as_user = [] if user is None else ["setpriv", f"--reuid={user}", f"--regid={user}", "--clear-groups"]
    procs = [subprocess.Popen([dask_cli, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sf)], cwd=tmp_path, **quiet)]  # fmt: skip
    try:
        for _ in range(300):
            if sf.exists() and sf.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sf.read_text())["address"]
        procs.append(subprocess.Popen([*as_user, dask_cli, "worker", address, "--no-nanny", "--nthreads", "1",
                                       "--no-dashboard"], cwd=worker_dir, **quiet))  # fmt: skip
        with warnings.catch_warnings():  # the other user's Python may be another patch release: not tested here
            warnings.simplefilter("ignore")
            with Client(address, timeout=10) as c:
                c.wait_for_workers(1, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=30)


def _bags_in(folder: Path) -> Path:
    """The straight baglist and its bags, copied into ``folder``: the baglist's path there."""
    folder.mkdir(parents=True, exist_ok=True)
    for f in SIM.glob("straight*"):
        shutil.copy(f, folder / f.name)
    return folder / "straight.baglist"


def test_a_worker_without_the_bags_path_is_one_line_naming_the_bag_and_the_worker(tmp_path, capsys, monkeypatch):
    """The client finds the bags (a path relative to its folder); the worker, started in another folder,
    does not: one line naming the bag and the worker's address, nothing written."""
    _bags_in(tmp_path / "client")
    (tmp_path / "worker").mkdir()
    with _cluster(tmp_path, tmp_path / "worker") as address:
        monkeypatch.chdir(tmp_path / "client")
        line = one_error(*run(["extract", "straight.baglist", "--out", "L.csv", "--scheduler", address], capsys)[::2],
                         "straight_1.bag: the Dask worker tcp://127.0.0.1:", "cannot read it", "no such file")  # fmt: skip
    assert "nothing written" in line and not (tmp_path / "client" / "L.csv").exists()


def test_a_worker_that_may_not_read_the_bag_is_one_line_naming_the_bag_and_the_worker(capsys):
    """The bags in a folder only the client's user may read; the worker runs as another user: one line
    naming the bag and the worker's address, nothing written."""
    import tempfile

    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        pytest.skip("needs root and setpriv to run the worker as another user")
    top = Path(tempfile.mkdtemp(prefix="jou-dask-"))  # not pytest's folder: the other user must enter it
    try:
        top.chmod(0o755)
        if any(d.stat().st_mode & 0o001 == 0 for d in top.parents):
            pytest.skip("the other user cannot reach the temporary folder")
        baglist = _bags_in(top / "private")
        (top / "private").chmod(0o700)
        with _cluster(top, top, user=65534) as address:
            code, _, err = run(["extract", baglist, "--out", top / "L.csv", "--scheduler", address], capsys)
        # another user's Python may differ from the client's: distributed's warning is then one note line before
        notes = [x for x in err.splitlines() if x.startswith("jou: note: ")]
        assert all("package versions differ" in x for x in notes), err
        line = one_error(code, "".join(x + "\n" for x in err.splitlines() if not x.startswith("jou: note: ")),
                         "straight_1.bag: the Dask worker tcp://127.0.0.1:", "cannot read it", "permission denied")  # fmt: skip
        assert "nothing written" in line and not (top / "L.csv").exists()
    finally:
        shutil.rmtree(top, ignore_errors=True)


def test_a_version_mismatch_warning_is_one_line(capsys):
    """distributed warns in a table of many lines when the cluster's packages differ from the client's
    (a worker on another Python): one line on stderr naming the packages, no raw warning."""
    import warnings

    from distributed.versions import VersionMismatchWarning

    from jou_lib.pipeline.batch import _version_note

    table = ("Mismatched versions found\n\n+---------+--------+-----------+---------+\n| Package | Client | Scheduler | Workers |\n"
             "+---------+--------+-----------+---------+\n| python  | 3.11.7 | 3.11.7    | 3.11.2  |\n"
             "+---------+--------+-----------+---------+")  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.warn(table, VersionMismatchWarning, stacklevel=1)
    _version_note("tcp://10.0.0.2:8786", caught)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "tcp://10.0.0.2:8786" in err and "(python)" in err and "Warning" not in err, err
