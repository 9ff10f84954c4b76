"""The ``jou`` executable's entry point: a Ctrl-C is handled before the command line is imported.

The console script calls :func:`main`; ``python -m jou_lib`` does the same. Until
:func:`jou_lib.cli.main` installs its own handlers (SIGINT, SIGTERM, SIGHUP raise and every
temporary file is removed), a SIGINT while the command line loads ends with the same one-line
message and exit status 130, not a ``KeyboardInterrupt`` traceback. Nothing has been written then.

Before numpy loads, :func:`main` also pins the floating-point environment of ``make report`` and
``make test`` (:func:`jou_lib.fpenv.apply_pinned_environment`; a variable the caller set is kept), so
that what ``jou`` writes has the same bits on every x86-64 machine as the report and the tests: NumPy's
AVX-512 ``exp``/``log``/``arctan2`` round differently from its AVX2 ones and moved the legs' last digits
on an AVX-512 CPU. One OpenBLAS thread also spares a process the idle threads OpenBLAS starts per CPU
(``--jobs`` runs bags in processes, not BLAS threads).
"""

from __future__ import annotations

import os
import signal
import sys


def _starting(signum: int, frame) -> None:
    """The start-up handler: one line, exit 128 + n. It stays installed until :func:`jou_lib.cli.main`
    installs its own (which put Python's default back, not this one, when they end: marked ``startup``)."""
    name = signal.Signals(signum).name
    try:
        os.write(2, f"jou: error: jou: interrupted by {name} while starting; nothing done\n".encode())
    finally:
        os._exit(128 + signum)  # nothing to clean up yet: no file is open for writing


_starting.startup = True  # type: ignore[attr-defined]


def main() -> int:
    """Install the start-up handler, import the command line, run it."""
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # an ignored SIGINT (nohup) stays ignored
        signal.signal(signal.SIGINT, _starting)
    from .fpenv import apply_pinned_environment  # noqa: PLC0415 - no numpy: before anything loads it

    apply_pinned_environment()
    from .cli import main as run  # noqa: PLC0415 - here, after the handler: this import is the start-up

    # no hand-back to Python's default here: a SIGINT that arrives during the import can be run by Python
    # only later, under whatever handler is then installed; jou_lib.cli.main replaces this one with its own
    return run()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
