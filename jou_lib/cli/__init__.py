"""The ``jou`` command line: a thin layer over the library (SPEC §4).

Every subcommand calls one library function. User errors (:class:`jou_lib.errors.JouError`,
operating-system errors included: a read-only folder, a full disk, a closed stdout) end with exit
status 1 and one line ``jou: error: <where>: <what>``; usage errors exit 2. SIGINT, SIGTERM and
SIGHUP end with one line and exit status 128 + the signal (130, 143, 129), temporary files removed
and earlier outputs intact. ``--out`` is checked before any work: never one of the inputs.

Modules: :mod:`.run` (:func:`main`, the signals, the one-line errors), :mod:`.parser`
(:func:`build_parser`), :mod:`.commands` (the subcommands), :mod:`.jou_import` (``jou import``) and
:mod:`.options` (what every command does with its options); ``python -m jou_lib.cli`` runs
:mod:`.__main__`. Each name is imported from its module when first used (:mod:`jou_lib.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .run import main
    from .parser import build_parser

_EXPORTS = {
    "main": ".run",
    "build_parser": ".parser",
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "main",
    "build_parser",
]
