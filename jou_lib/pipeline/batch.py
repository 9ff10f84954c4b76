"""The batch runner: one function applied to many bags, in worker processes, results in input order.

The computing stages (:mod:`jou_lib.pipeline.recording` … :mod:`jou_lib.pipeline.legs`) know nothing of
processes: a per-bag function of theirs (``task(*args)``, returning a result or raising
:class:`jou_lib.errors.JouError`) is given here with its arguments per bag. :func:`bag_results` runs it
in this process (``jobs`` 1) or in ``jobs`` forked worker processes, and yields each bag's result (a
``JouError`` as a value: the caller reports the first in input order) as they come in input order. A
worker killed (SIGKILL, the OOM killer) is one error naming the bag it was reading; a signal to the
parent ends every worker with it, also one that comes while the workers are forked; a parent killed
outright (SIGKILL) takes its workers with it (Linux); nothing is left running or written when the
caller's loop ends by an error or a signal.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from pathlib import Path

from ..errors import JouError

__all__ = ["bag_results", "dask_results", "default_jobs"]

#: The worker's record of the bags it starts: ``_STARTED[i]`` is the pid of the worker that took bag i.
_STARTED = None
#: The per-bag function of this process (set by :func:`bag_results`, or in a worker by :func:`_worker_init`).
_TASK = None
#: The signals a worker leaves to its parent (module :mod:`jou_lib.cli`: they end ``jou`` cleanly).
_PARENT_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def _worker_init(started=None, tmp_root: str | None = None, task=None) -> None:
    """A worker process reads with one thread (the processes already share the CPUs) and leaves the
    signals to its parent: it starts with them blocked (:func:`bag_results` forks it so), ignores
    SIGINT (a Ctrl-C reaches the whole process group; the parent ends its workers), and dies at once
    of SIGTERM and SIGHUP (the parent reports which bag it was reading, :func:`_broken_pool_error`).
    ``started``: the shared array in which it writes its pid at the index of each bag it takes;
    ``tmp_root``: the parent's temporary folder, where a salvaged bag is written (the parent removes
    it whatever becomes of the worker); ``task``: the per-bag function (inherited by the forked
    worker, not pickled: the function the parent holds, even one replaced at run time)."""
    import signal

    from ..io.bags import fast

    global _STARTED, _TASK
    fast.FAST_THREADS = 1
    _STARTED = started
    _TASK = task
    if tmp_root is not None:
        tempfile.tempdir = tmp_root
    sigs = [getattr(signal, n) for n in _PARENT_SIGNALS if hasattr(signal, n)]
    for sig in sigs:
        signal.signal(sig, signal.SIG_IGN if sig == signal.SIGINT else signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, sigs)


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel to end this process with SIGKILL when its parent dies (Linux ``prctl``
    PR_SET_PDEATHSIG): a parent killed outright (SIGKILL: the OOM killer, ``kill -9``) runs no handler,
    and its workers, holding both ends of their work queue, would wait for work for ever, holding the
    caller's pipes open. Elsewhere nothing is asked (the parent's signal handlers still end them)."""
    import ctypes
    import signal

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:  # the parent died before the request: it will not come
        os._exit(1)


def _worker_context():
    """The pool's multiprocessing context: fork (the workers inherit the per-bag function, see
    :func:`_worker_init`), each worker asking first of all to die with its parent (:func:`_die_with_parent`)."""
    from multiprocessing.context import ForkContext, ForkProcess

    class WorkerProcess(ForkProcess):
        def run(self):
            _die_with_parent(self._parent_pid)
            super().run()

    class WorkerContext(ForkContext):
        Process = WorkerProcess

    return WorkerContext()


def _run_bag(args: tuple):
    index, *work = args
    if _STARTED is not None:
        _STARTED[index] = os.getpid()
    try:
        return _TASK(*work)
    except JouError as err:  # returned, not raised: the first error in input order is the one reported
        return err


def _broken_pool_error(bags: list[Path], done: int, procs: dict, started) -> JouError:
    """The one-line error of a worker process that died (killed: SIGKILL, SIGTERM, the OOM killer),
    naming the bag it was reading (from ``started``) and how it ended; ``done``: the bags already
    taken. Once one worker dies the pool ends the others with SIGTERM, so a death by another signal
    or an exit status is the cause; when every worker died of SIGTERM, the bags then being read are
    all named (which worker was killed first the exit statuses cannot tell)."""
    import signal

    how = {}
    for pid, proc in procs.items():
        proc.join(timeout=5)
        code = proc.exitcode
        if code is not None and code != 0:
            how[pid] = f"killed by {signal.Signals(-code).name}" if code < 0 and -code in signal.valid_signals() else f"exit status {code}"
    reading: dict[int, int] = {}  # pid -> the last bag it took (bags are taken in order)
    for i in range(len(bags)):
        if started[i] in how:
            reading[started[i]] = i
    reading = {pid: i for pid, i in reading.items() if i >= done}
    cause = [pid for pid in reading if how[pid] != "killed by SIGTERM"] or list(reading)
    if not cause:  # died before it took a bag
        what = next(iter(how.values()), "it ended without a result")
        return JouError(str(bags[done]), f"a worker process died before it took this bag ({what}); nothing written")
    taken = sorted(reading[pid] for pid in cause)
    first = bags[taken[0]]
    others = "".join(f" or {bags[i].name}" for i in taken[1:])
    return JouError(str(first), f"the worker process reading it{others} died ({how[cause[0]]}); nothing written")


def _results(bags: list[Path], results, procs: dict, started):
    """The results in input order, a worker process that died becoming the one-line error naming its bag."""
    from concurrent.futures.process import BrokenProcessPool

    it = iter(results)
    for k in range(len(bags)):
        try:
            res = next(it)
        except BrokenProcessPool:
            raise _broken_pool_error(bags, k, procs, started) from None
        yield res


def default_jobs() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def bag_results(task: Callable, args: Sequence[tuple], bags: Sequence[Path], jobs: int | None = 1, *,
                progress: bool = False, salvage: bool = False, scheduler: str | None = None) -> Iterator[Iterator]:  # fmt: skip
    """``task(*args[i])`` for every bag ``bags[i]``, as an iterator of results in input order.

    ``jobs``: worker processes (None: :func:`default_jobs`; at most one per bag; 1: this process).
    ``progress``: a progress bar over the bags on stderr. ``salvage``: the workers write salvaged bags
    in a temporary folder of this process, removed at the end. Leaving the ``with`` block by an
    exception (an error, a signal) kills the workers at once; they hold no output. ``scheduler``: a
    Dask distributed scheduler's address, or ``local:N`` for a local cluster of N worker processes,
    instead of ``jobs`` (:func:`dask_results`).
    """
    if scheduler is not None:
        with dask_results(task, args, bags, scheduler, progress=progress) as results:
            yield results
        return
    bags = list(bags)
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    jobs = min(jobs, len(args))
    held: dict = {"procs": {}, "pool": None, "tmp_root": None}  # filled by _start_pool before a signal can come
    started = None
    try:  # from before the pool exists: a signal held back while it forks comes at the unblock, in here
        if jobs <= 1:
            global _TASK
            _TASK = task
            results = map(_run_bag, [(i, *a) for i, a in enumerate(args)])
        else:
            started = _pid_array(len(args))
            results = _start_pool(task, args, jobs, salvage, started, held)
        if progress:
            from tqdm import tqdm

            results = tqdm(results, total=len(args), desc="bags", unit="bag")
        yield _results(bags, results, held["procs"], started)
    except BaseException:
        for proc in held["procs"].values():  # an error or a signal: the workers end with the parent, now (no output)
            proc.kill()
        raise
    finally:
        if held["pool"] is not None:
            held["pool"].shutdown(wait=True)  # not cancel_futures (_start_pool): the pool marks killed workers broken
        if held["tmp_root"] is not None:
            shutil.rmtree(held["tmp_root"], ignore_errors=True)


def _pid_array(n: int):
    """A shared array of ``n`` pids: the worker that took each bag (written by :func:`_run_bag`)."""
    import multiprocessing

    return multiprocessing.Array("q", n, lock=False)


def _start_pool(task: Callable, args: Sequence[tuple], jobs: int, salvage: bool, started, held: dict):
    """The worker pool of :func:`bag_results` with every bag submitted: the iterator of its results.
    ``held`` gets the pool, its workers (pid -> process) and the salvage folder before the signals
    are unblocked, so that the caller ends them whatever comes then."""
    import signal

    if salvage:
        held["tmp_root"] = tempfile.mkdtemp(prefix="jou-salvage-")
    sigs = [getattr(signal, n) for n in _PARENT_SIGNALS if hasattr(signal, n)]
    # the workers are forked with the signals blocked (they unblock them once their own handlers are
    # set), so none runs the parent's handler; a signal to the parent meanwhile waits, and comes at the
    # unblock below: in the caller's block that ends the workers, which ``held`` names by then
    signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        held["pool"] = pool = ProcessPoolExecutor(max_workers=jobs, mp_context=_worker_context(), initializer=_worker_init,
                                                  initargs=(started, held["tmp_root"], task))  # fmt: skip
        # futures, not pool.map: its iterator cancels them when a signal interrupts it, and a cancelled
        # future that the pool then marks broken is an InvalidStateError traceback in its thread (CPython 3.11)
        futures = [pool.submit(_run_bag, (i, *a)) for i, a in enumerate(args)]
    finally:
        if held["pool"] is not None:  # the workers: to end them with the parent, and to tell how one died
            held["procs"].update(held["pool"]._processes or {})
        signal.pthread_sigmask(signal.SIG_UNBLOCK, sigs)
    return (f.result() for f in futures)


# --- past one machine: Dask distributed -----------------------------------------------------------

#: Seconds to reach a scheduler before giving up.
SCHEDULER_TIMEOUT_S = 10.0


def _dask_client(address: str, owned: list):
    """A client of the scheduler at ``address``, or of a local cluster (``local:N``, appended to ``owned``
    as soon as it exists: a signal while it starts is held back until then, so it is always closed)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise JouError("--scheduler", "needs dask.distributed (pip install 'dask[distributed]'; environment.txt pins it); "
                                      "--jobs N runs on this machine without it") from None  # fmt: skip
    import logging

    if address.startswith("local:"):
        n = address[6:]
        if not n.isdigit() or int(n) < 1:
            raise JouError("--scheduler", f"local:N needs a number of workers >= 1, got {address!r}")
        from ..io.common import deferred_interrupts

        with deferred_interrupts():  # a half-started cluster cannot be closed (distributed asserts at exit)
            owned.append(LocalCluster(n_workers=int(n), threads_per_worker=1, processes=True, dashboard_address=None,
                                      silence_logs=logging.ERROR))  # fmt: skip
        return Client(owned[-1])
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            client = Client(address, timeout=SCHEDULER_TIMEOUT_S)
        _version_note(address, caught)
        return client
    except (OSError, TimeoutError, ValueError) as err:
        raise JouError(address, f"cannot reach the Dask scheduler there ({type(err).__name__}: "
                                f"{str(err).splitlines()[0] if str(err) else 'no answer'}); nothing written")  # fmt: skip


def _version_note(address: str, caught: list) -> None:
    """distributed's warning that the scheduler's or the workers' packages differ from the client's (a
    table of many lines) as one line on stderr; any other warning of the connection, one line each."""
    import re

    for w in caught:
        text = str(w.message)
        if type(w.message).__name__ == "VersionMismatchWarning":
            names = [n for n in re.findall(r"^\|\s*([\w.-]+)\s*\|", text, flags=re.M) if n.lower() != "package"]
            text = (f"the Dask cluster's package versions differ from this client's ({', '.join(names) or 'see dask'}): "
                    "its results may differ from --jobs")  # fmt: skip
        print(f"jou: note: {address}: {' '.join(text.split())}", file=sys.stderr)


def _unreadable_here(bag: str | os.PathLike) -> str | None:
    """Why this process cannot read the bag at ``bag`` (a file, or a ROS2 bag's folder), or None."""
    import stat

    try:
        mode = os.stat(bag).st_mode
    except OSError as err:
        return (err.strerror or type(err).__name__).lower()
    return None if os.access(bag, os.R_OK | (os.X_OK if stat.S_ISDIR(mode) else 0)) else "permission denied"


def _dask_call(task: Callable, args: tuple, bag: str | os.PathLike | None = None):
    """The per-bag function on a Dask worker: its result, or the JouError it raised (returned). An
    error (a JouError or an OSError) on a bag that this worker cannot read (the client found it: the
    worker is on another machine, in another folder or runs as another user) is the error naming the
    bag and the worker instead."""
    from ..io.bags import fast

    fast.FAST_THREADS = 1  # a worker process per core: one reading thread each
    try:
        return task(*args)
    except (JouError, OSError) as err:  # an OSError: one the reader let through (a folder it may not enter)
        why = None if bag is None else _unreadable_here(bag)
        if why is None:
            if isinstance(err, JouError):
                return err
            raise
    from dask.distributed import get_worker

    where = "" if Path(bag).is_absolute() else f", relative to its folder {os.getcwd()}"
    return JouError(str(bag), f"the Dask worker {get_worker().address} cannot read it ({why} there{where}); "
                              "every worker reads the bags at the paths the client gives; nothing written")  # fmt: skip


@contextmanager
def dask_results(task: Callable, args: Sequence[tuple], bags: Sequence[Path], scheduler: str, *,
                 progress: bool = False) -> Iterator[Iterator]:  # fmt: skip
    """:func:`bag_results` on a Dask distributed cluster: the same per-bag function, the results in input
    order (each released once taken: the client holds no more than the bags not yet taken). The workers
    read the bags where they are (paths as given: a worker without access to one returns the error
    naming the bag and the worker, :func:`_dask_call`). A worker that dies with a bag is one error
    naming the bag; leaving the block (an error, a signal) cancels every task and closes the client
    (and a local cluster)."""
    client, owned, futures = None, [], []
    try:
        client = _dask_client(scheduler, owned)
        futures = client.map(_dask_call, [task] * len(args), list(args), [str(b) for b in bags], pure=False)
        results = _dask_in_order(futures, list(bags))
        if progress:
            from tqdm import tqdm

            results = tqdm(results, total=len(args), desc="bags", unit="bag")
        yield results
    finally:
        try:
            if client is not None:
                client.cancel([f for f in futures if f is not None])
                client.close()
        finally:
            for c in owned:
                c.close()


def _dask_in_order(futures: list, bags: list[Path]):
    from dask.distributed import KilledWorker

    for k, (f, bag) in enumerate(zip(futures, bags)):
        try:
            res = f.result()
        except KilledWorker:
            raise JouError(str(bag), "the Dask worker reading it died (killed, or out of memory); nothing written") from None
        futures[k] = None  # released: the cluster forgets a result once taken
        yield res
