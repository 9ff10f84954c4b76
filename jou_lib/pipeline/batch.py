"""The batch runner: one function applied to many bags, in worker processes, results in input order.

The computing stages (:mod:`jou_lib.pipeline.recording` … :mod:`jou_lib.pipeline.legs`) know nothing of
processes: a per-bag function of theirs (``task(*args)``, returning a result or raising
:class:`jou_lib.errors.JouError`) is given here with its arguments per bag. :func:`bag_results` runs it
in this process (``jobs`` 1) or in ``jobs`` forked worker processes, and yields each bag's result (a
``JouError`` as a value: the caller reports the first in input order) as they come in input order. A
worker killed (SIGKILL, the OOM killer) is one error naming the bag it was reading; a signal to the
parent ends every worker with it; nothing is left running or written when the caller's loop ends by an
error or a signal.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from pathlib import Path

from ..errors import JouError

__all__ = ["bag_results", "default_jobs"]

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
                progress: bool = False, salvage: bool = False) -> Iterator[Iterator]:  # fmt: skip
    """``task(*args[i])`` for every bag ``bags[i]``, as an iterator of results in input order.

    ``jobs``: worker processes (None: :func:`default_jobs`; at most one per bag; 1: this process).
    ``progress``: a progress bar over the bags on stderr. ``salvage``: the workers write salvaged bags
    in a temporary folder of this process, removed at the end. Leaving the ``with`` block by an
    exception (an error, a signal) kills the workers at once; they hold no output.
    """
    bags = list(bags)
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    jobs = min(jobs, len(args))
    procs: dict = {}
    started = pool = tmp_root = None
    if jobs <= 1:
        global _TASK
        _TASK = task
        results = map(_run_bag, [(i, *a) for i, a in enumerate(args)])
    else:
        import multiprocessing
        import signal

        started = multiprocessing.Array("q", len(args), lock=False)  # the pid of the worker that took each bag
        if salvage:
            tmp_root = tempfile.mkdtemp(prefix="jou-salvage-")
        sigs = [getattr(signal, n) for n in _PARENT_SIGNALS if hasattr(signal, n)]
        # the workers are forked with the signals blocked (they unblock them once their own handlers are
        # set), so none runs the parent's handler; a signal to the parent meanwhile waits, and comes below
        signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
        try:
            pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init, initargs=(started, tmp_root, task))
            # futures, not pool.map: its iterator cancels them when a signal interrupts it, and a cancelled
            # future that the pool then marks broken is an InvalidStateError traceback in its thread (CPython 3.11)
            futures = [pool.submit(_run_bag, (i, *a)) for i, a in enumerate(args)]
            procs = dict(pool._processes or {})  # the workers, to end them with the parent and to tell how one died
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, sigs)
        results = (f.result() for f in futures)
    if progress:
        from tqdm import tqdm

        results = tqdm(results, total=len(args), desc="bags", unit="bag")
    try:
        yield _results(bags, results, procs, started)
    except BaseException:
        if pool is not None:  # an error or a signal: the workers end with the parent, now (they hold no output)
            for proc in procs.values():
                proc.kill()
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True)  # not cancel_futures (see above): once the workers are gone, the pool marks them broken
        if tmp_root is not None:
            shutil.rmtree(tmp_root, ignore_errors=True)
