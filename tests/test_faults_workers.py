"""Worker processes of ``jou extract --jobs N`` under real signals and real kills (issue 20 item 9).

A worker that dies (SIGKILL, SIGTERM: the OOM killer, a user's ``kill``) ends the parent with exit
status 1 and one line naming the bag that worker was reading, instead of a BrokenProcessPool
traceback; a signal to the parent ends every worker with it (none is left running, the parent does
not wait for them) and nothing is written, whenever it comes: while the workers start, while they
work, before the output is written. The moments are made, not timed: the child process runs jou with
one function wrapped to announce itself (a marker file holding its pid) and wait, as
tests/test_faults.py does, so the signal or the kill always lands there.
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import synth_robot as sr  # noqa: E402

CHILD_MEMORY = 3 << 30

_PAUSED = """
import importlib, os, sys, time
module, name = {target!r}.split(":")
m = importlib.import_module(module)
orig, calls = getattr(m, name), [0]
def paused(*a, **k):
    calls[0] += 1
    if calls[0] == {nth}:
        with open({marker!r} + "." + str(os.getpid()), "w") as fh:
            fh.write(str(os.getpid()) + " " + (str(a[0]) if a else ""))
        time.sleep(120)
    return orig(*a, **k)
setattr(m, name, paused)
from jou_lib.cli import main
sys.exit(main({argv!r}))
"""


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Three small bags of a mocap lab and their setup (tests/synth_robot.py)."""
    root = tmp_path_factory.mktemp("workers")
    drive = sr.Drive(((0.0, 0.0, 1.0), (0.2, 0.0, 8.0), (0.0, 0.0, 1.0)))
    rec = sr.record(drive, jitter_m=3e-4, seed=2)
    paths = [rec.write(root / f"run{k}.bag") for k in range(3)]
    setup = root / "lab.yaml"
    setup.write_text(
        "name: lab\ntopics: {odom_filtered: /odom}\n"
        f"reference: {{kind: pose, topic: {sr.MOCAP_TOPIC}, body_in_base: [0, 0, 0], clock_offset: 0}}\n"
        "legs: {split: distance, length: 0.5}\ngroups: {by: measured, vx_edges: [0.1, 0.3], vtheta_edges: [-1, 1]}\n"
    )
    return {"root": root, "bags": paths, "setup": setup}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie is not running
        return fh.read().split(")")[-1].split()[0] != "Z"


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc/*/stat)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _paused(bags, tmp_path, target: str, nth: int = 1):
    """Start ``jou extract --jobs 2`` with ``target`` pausing at its ``nth`` call (in the parent or in
    a worker); returns the process, the output path and the pids that announced themselves."""
    out = tmp_path / "out" / "LEGS.csv"
    marker = tmp_path / "paused"
    argv = ["extract", *map(str, bags["bags"]), "--setup", str(bags["setup"]), "--jobs", "2", "--out", str(out)]
    code = _PAUSED.format(target=target, nth=nth, marker=str(marker), argv=argv)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_DATA, (CHILD_MEMORY, CHILD_MEMORY)))  # fmt: skip
    for _ in range(3000):
        found = sorted(tmp_path.glob("paused.*"))
        if found or p.poll() is not None:
            break
        time.sleep(0.1)
    assert found, p.communicate(timeout=60)
    time.sleep(0.2)  # the other worker, if it pauses too, announces itself
    announced = [f.read_text().split(" ", 1) for f in sorted(tmp_path.glob("paused.*")) if f.read_text()]
    pids = [int(a[0]) for a in announced]
    _paused.bags = {int(a[0]): a[1] for a in announced}  # pid -> the bag it reads (when the paused function takes one)
    return p, out, pids


def _finish(p) -> tuple[int, str]:
    try:
        _, err = p.communicate(timeout=60)  # the paused workers sleep 120 s: the parent must not wait for them
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_worker_is_one_line_naming_its_bag(bags, tmp_path, sig):
    p, out, pids = _paused(bags, tmp_path, "jou_lib.pipeline.extract:_bag_legs")
    assert pids and p.pid not in pids  # workers, not the parent
    os.kill(pids[0], sig)
    code, err = _finish(p)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1, err
    assert lines[0].startswith("jou: error: ") and f"killed by {sig.name}" in lines[0] and "nothing written" in lines[0]
    assert "Traceback" not in err and "BrokenProcessPool" not in err
    killed = Path(_paused.bags[pids[0]]).name
    assert f"{killed}: the worker process reading it" in lines[0] or f"or {killed} died" in lines[0], lines[0]
    if sig == signal.SIGKILL:  # the pool ends the other workers with SIGTERM: the SIGKILL is the cause, and named alone
        assert f"{killed}: the worker process reading it died (killed by SIGKILL)" in lines[0], lines[0]
    assert not out.exists() and not [q for q in tmp_path.rglob("*.tmp")]
    assert not any(_alive(pid) for pid in pids)  # the other worker ended too


@pytest.mark.parametrize("target, where", [
    ("jou_lib.pipeline.batch:_worker_init", "worker"),  # while the workers start
    ("jou_lib.pipeline.extract:_bag_legs", "worker"),  # while they read their bags
    ("jou_lib.io.formats.legs:write_legs", "parent"),  # every bag done, before the output is written
])  # fmt: skip
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_the_parent_ends_every_worker(bags, tmp_path, target, where, sig):
    p, out, pids = _paused(bags, tmp_path, target)
    assert (p.pid in pids) == (where == "parent")
    children = _children(p.pid)  # the workers
    assert len(children) == 2 or where == "parent", children
    p.send_signal(sig)
    code, err = _finish(p)
    assert code == 128 + sig, err
    lines = err.strip().splitlines()  # the notes of the bags read (the parent paused before writing), then one error
    assert lines[-1] == f"jou: error: jou extract: interrupted by {sig.name}; no partial or temporary file left", err
    assert "Traceback" not in err and sum(ln.startswith("jou: error") for ln in lines) == 1
    assert len(lines) == 1 or where == "parent", err
    assert not out.exists() and not [q for q in tmp_path.rglob("*.tmp")]
    assert not any(_alive(pid) for pid in children + pids)


def test_the_output_does_not_depend_on_the_workers(bags, tmp_path):
    """--jobs 2 and --jobs 1 write the same bytes (the workers' signal handling changes nothing else)."""
    from jou_lib.cli import main

    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for out, jobs in ((a, 1), (b, 2)):
        assert main(["extract", *map(str, bags["bags"]), "--setup", str(bags["setup"]), "--jobs", str(jobs), "--out", str(out)]) == 0
    assert a.read_bytes() == b.read_bytes()
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_a_swallowed_interrupt_still_ends_the_command(tmp_path, monkeypatch, capsys):
    """The handler raises wherever the main thread is; in a finaliser (or a library's ``except
    BaseException``) its exception is lost, and later signals are ignored while the first unwinds: the
    command then went on, wrote its output and exited 0 (the SIGTERM lost while the workers start). The
    signal is kept, and an output is not published after it: exit 143, nothing written."""
    import signal as _signal

    from jou_lib.cli import main
    from jou_lib.io.common import interrupt
    from jou_lib.models import quadratic
    from jou_lib.studies.published import PUBLISHED_STATISTICS

    real = quadratic.fit_model

    def swallowing(*a, **k):
        try:
            interrupt(_signal.SIGTERM)  # as the handler, run inside code that swallows its exception
        except BaseException:  # noqa: BLE001 - what a finaliser does
            pass
        return real(*a, **k)

    monkeypatch.setattr(quadratic, "fit_model", swallowing)
    out = tmp_path / "MODEL.yaml"
    assert main(["fit", str(PUBLISHED_STATISTICS), "--out", str(out)]) == 128 + _signal.SIGTERM
    assert capsys.readouterr().err.strip().splitlines() == ["jou: error: jou fit: interrupted by SIGTERM; no partial or temporary file left"]
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("target", ["jou_lib.pipeline.extract:_bag_legs", "jou_lib.pipeline.batch:_worker_init"])
def test_a_parent_killed_outright_takes_its_workers_with_it(bags, tmp_path, target):
    """SIGKILL to the parent (the OOM killer choosing it, ``kill -9``, a supervisor's last resort) runs
    no handler of jou's: its workers, paused in a bag or as they start, went on for ever (an idle one
    waits for work on a queue it holds both ends of), holding the caller's pipes open: the caller
    waiting for the command's output hung. They end with the parent."""
    p, out, pids = _paused(bags, tmp_path, target)
    children = _children(p.pid)
    assert len(children) == 2, children
    p.kill()
    p.wait()
    for _ in range(100):
        left = [c for c in children if _alive(c)]
        if not left:
            break
        time.sleep(0.1)
    for c in left:  # this test's own processes: not left behind whatever the result
        os.kill(c, signal.SIGKILL)
    p.communicate(timeout=60)
    assert not left, f"workers still running 10 s after their parent was killed: {left}"
    assert not out.exists()
