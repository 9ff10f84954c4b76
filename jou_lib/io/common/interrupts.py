"""Interrupts: :func:`interrupt`, the signal handler ``jou`` installs for SIGINT, SIGTERM and SIGHUP,
raises :class:`Interrupted`; :func:`deferred_interrupts` holds a signal back while several renames
publish one output. The state of the signals taken lives here alone.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

__all__ = ["Interrupted", "interrupt", "deferred_interrupts", "raise_swallowed_interrupt", "pending_interrupt"]


# --- interrupts ------------------------------------------------------------------------------


class Interrupted(KeyboardInterrupt):
    """Raised by :func:`interrupt` on SIGINT, SIGTERM or SIGHUP; ``signum`` is the signal."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(signum).name)


_DEFER = 0
_PENDING: list[int] = []
_TAKEN = False  # an interrupt was raised: later ones are ignored while the stack unwinds


def interrupt(signum: int, frame=None) -> None:
    """Signal handler: raise :class:`Interrupted` (held back inside :func:`deferred_interrupts`;
    only the first signal counts, so cleaning up is not interrupted itself)."""
    global _TAKEN
    if _TAKEN:
        return
    if not _PENDING:  # also when raised: an Interrupted that code swallows still ends the command
        _PENDING.append(signum)
    if _DEFER:
        return
    _TAKEN = True
    raise Interrupted(signum)


def raise_swallowed_interrupt() -> None:
    """Raise :class:`Interrupted` again if a signal was taken but the command goes on: the handler
    runs wherever the main thread is, and in a finaliser or a library's ``except BaseException`` its
    exception is lost. Called before an output is published, so such a run ends interrupted with
    nothing written, not with exit 0."""
    if _TAKEN and _PENDING and not _DEFER:
        raise Interrupted(_PENDING[0])


def reset_interrupts() -> None:
    """Forget earlier interrupts (``jou`` calls this when it installs :func:`interrupt`)."""
    global _TAKEN, _DEFER
    _TAKEN, _DEFER = False, 0
    _PENDING.clear()


def pending_interrupt() -> int | None:
    """A signal held back and not raised yet (its number), or None."""
    return _PENDING[0] if _PENDING else None


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold :func:`interrupt` back inside the block; a signal received there is raised when the
    block ends normally (and stays pending, :func:`pending_interrupt`, if it ends in an error)."""
    global _DEFER, _TAKEN
    _DEFER += 1
    try:
        yield
    finally:
        _DEFER -= 1
    if not _DEFER and _PENDING and not _TAKEN:
        signum = _PENDING[0]
        _TAKEN = True
        raise Interrupted(signum)
