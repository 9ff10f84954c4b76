"""File I/O shared by every reader and writer of jou's files (the modules of :mod:`jou_lib.io.formats`,
the bag writer and export, the simulators).

**Outputs** are atomic: written to a temporary file beside the target, then renamed, so a failed or
interrupted run never leaves a half-written file or a temporary file behind, and a previous output
stays intact. Every failure of the operating system (a read-only or missing folder, a full disk, a
file-size limit, a name too long) is a :class:`JouError` naming the output; outputs get the user's
umask. :func:`check_output` is the shared validation of an output path, :func:`refuse_inputs` the
rule that an output never overwrites one of the inputs.

**Inputs** are read with errors that name the file: only regular files are read (a device such as
``/dev/zero`` or a FIFO is refused, not read forever); a UTF-8 byte-order mark is accepted.

**Interrupts**: :func:`interrupt` is the signal handler ``jou`` installs for SIGINT, SIGTERM and SIGHUP:
it raises :class:`Interrupted` (a :class:`KeyboardInterrupt`), so every ``finally`` removes its
temporary files; :func:`deferred_interrupts` holds a signal back while several renames publish one
output, so that output is either the old one or the complete new one.

Modules: :mod:`.outputs` (output paths checked, folders, atomic writes), :mod:`.interrupts`
(the signal handler and the held-back signals), :mod:`.inputs` (regular files, text, CSV),
:mod:`.values` (the numbers and booleans of a field) and :mod:`.strict_yaml` (YAML read strictly).
Each name is imported from its module when first used (:mod:`jou_lib.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .values import as_double, parse_bool, parse_float, parse_int, yaml_number
    from .outputs import (
        atomic_write, check_output, refuse_inputs, ensure_folder, created_folder, missing_folders,
        remove_empty_folders, make_temporary_folder, temporary_folder, publish_folder, atomic_files,
        staged_folder, relocated, user_umask, os_reason
    )
    from .inputs import require_regular_file, read_text, read_csv_rows, csv_line
    from .strict_yaml import read_yaml
    from .interrupts import Interrupted, interrupt, deferred_interrupts, raise_swallowed_interrupt, pending_interrupt

_EXPORTS = {
    "as_double": ".values",
    "parse_bool": ".values",
    "parse_float": ".values",
    "parse_int": ".values",
    "yaml_number": ".values",
    "atomic_write": ".outputs",
    "check_output": ".outputs",
    "refuse_inputs": ".outputs",
    "ensure_folder": ".outputs",
    "created_folder": ".outputs",
    "missing_folders": ".outputs",
    "remove_empty_folders": ".outputs",
    "make_temporary_folder": ".outputs",
    "temporary_folder": ".outputs",
    "publish_folder": ".outputs",
    "atomic_files": ".outputs",
    "staged_folder": ".outputs",
    "relocated": ".outputs",
    "user_umask": ".outputs",
    "os_reason": ".outputs",
    "NAME_MAX": ".outputs",  # not in __all__; importable from here as before the split
    "_tmp_prefix": ".outputs",  # not public; importable from here as before the split
    "require_regular_file": ".inputs",
    "read_text": ".inputs",
    "read_csv_rows": ".inputs",
    "csv_line": ".inputs",
    "read_yaml": ".strict_yaml",
    "MAX_YAML_BYTES": ".strict_yaml",  # not in __all__; importable from here as before the split
    "MAX_YAML_DEPTH": ".strict_yaml",  # not in __all__; importable from here as before the split
    "MAX_YAML_VALUES": ".strict_yaml",  # not in __all__; importable from here as before the split
    "Interrupted": ".interrupts",
    "interrupt": ".interrupts",
    "deferred_interrupts": ".interrupts",
    "raise_swallowed_interrupt": ".interrupts",
    "pending_interrupt": ".interrupts",
    "reset_interrupts": ".interrupts",  # not in __all__; importable from here as before the split
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "as_double",
    "atomic_write",
    "check_output",
    "refuse_inputs",
    "ensure_folder",
    "created_folder",
    "missing_folders",
    "remove_empty_folders",
    "make_temporary_folder",
    "temporary_folder",
    "publish_folder",
    "atomic_files",
    "staged_folder",
    "relocated",
    "user_umask",
    "os_reason",
    "require_regular_file",
    "read_text",
    "read_csv_rows",
    "csv_line",
    "read_yaml",
    "parse_bool",
    "parse_float",
    "parse_int",
    "yaml_number",
    "Interrupted",
    "interrupt",
    "deferred_interrupts",
    "raise_swallowed_interrupt",
    "pending_interrupt",
]
