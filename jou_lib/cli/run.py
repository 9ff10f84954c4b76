"""Running ``jou``: :func:`main`, the signals that end it cleanly and its one-line errors.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Sequence

from ..errors import JouError
from ..io.common import Interrupted, interrupt, os_reason, pending_interrupt, reset_interrupts
from .options import _note, _setup
from .parser import build_parser

__all__ = ["main"]


#: The signals that end ``jou`` cleanly: temporary files removed, earlier outputs kept, one line.
_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


@contextlib.contextmanager
def _interrupts_raise():
    """SIGINT, SIGTERM and SIGHUP raise :class:`~jou_lib.io.common.Interrupted` while ``jou``
    runs (so every ``finally`` removes its temporary files); a signal the caller ignores (``nohup``)
    stays ignored. The previous handlers come back afterwards (Python's default for ``jou``'s start-up
    handler, :func:`jou_lib.entry._starting`: the start is over)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    reset_interrupts()
    old = {}
    for sig in _SIGNALS:
        prev = signal.getsignal(sig)
        if prev is not signal.SIG_IGN:
            old[sig] = prev
            signal.signal(sig, interrupt)
    try:
        yield
    finally:
        for sig, prev in old.items():
            if getattr(prev, "startup", False):
                prev = signal.default_int_handler
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
        reset_interrupts()  # a signal this run took stays with this run (the library's next writes are not interrupted)


def _error(where: str, what: str) -> int:
    _note(f"jou: error: {JouError(where, what)}")
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``jou``; returns the exit status (0 ok, 1 user error, 2 usage error, 128 + n after
    signal n: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP)."""
    args = argparse.Namespace(command=None)
    with _interrupts_raise():
        try:
            args = build_parser().parse_args(argv)  # inside: a Ctrl-C while parsing ends like any other
            if sys.stdout is None or sys.stdout.closed:  # started with stdout closed (>&-)
                raise JouError("stdout", "closed; nothing done (redirect it, e.g. > /dev/null)")
            if getattr(args, "setup", None) is not None:  # every command refuses a broken --setup, used or not
                _setup(args)
            summary = args.func(args)
            if pending_interrupt() is not None:
                raise Interrupted(pending_interrupt())
            if summary:
                try:
                    print(summary)
                    sys.stdout.flush()
                except (OSError, ValueError) as err:  # /dev/full, a closed pipe
                    _stdout_to_devnull()
                    why = os_reason(err) if isinstance(err, OSError) else "closed"
                    return _error("stdout", f"cannot write the summary ({why}); the output itself was written")
        except JouError as err:
            if pending_interrupt() is not None:
                return _interrupted(args, pending_interrupt())
            _note(f"jou: error: {err}")
            return 1
        except Interrupted as sig:
            return _interrupted(args, sig.signum)
        except KeyboardInterrupt:
            return _interrupted(args, signal.SIGINT)
        except OSError as err:  # a last resort: every known case is a JouError naming its file
            return _error(err.filename or f"jou {args.command}", os_reason(err))
    return 0


def _interrupted(args: argparse.Namespace, signum: int) -> int:
    command = f"jou {args.command}" if getattr(args, "command", None) else "jou"
    _error(command, f"interrupted by {signal.Signals(signum).name}; no partial or temporary file left")
    return 128 + int(signum)


def _stdout_to_devnull() -> None:
    """After a failed write to stdout, point it at /dev/null, so that Python's flush at exit does
    not print a second error (the recipe of the Python documentation on SIGPIPE)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
