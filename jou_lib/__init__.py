"""jou_lib: a calibrated, validated model of the uncertainty of a wheeled robot's odometry.

Layers, each importing only those below it (``.importlinter``; docs/design.md's library map lists every
module): :mod:`.core` (pure math: geometry, statistics, the EKF), :mod:`.models` (the quadratic and
physical error models, the wheel kinematics, the §7 accumulator), :mod:`.io` (bags, jou's files,
setups), :mod:`.pipeline` (what a user runs: clock and body offsets, legs, groups, apply, annotate),
:mod:`.simulate` and :mod:`.importers` (data made or converted), :mod:`.studies` (what the notebooks
analyse), :mod:`.plotting`, :mod:`.cli`. User errors are :class:`jou_lib.errors.JouError`.

This file imports nothing: ``python -m jou_lib`` and the ``jou`` executable run it before
:mod:`jou_lib.entry` takes Ctrl-C, so it is kept to the few bytecodes of these assignments.
"""

__version__ = "0.1.0"
__all__ = ["JouError", "__version__"]


def __getattr__(name: str):
    if name == "JouError":  # jou_lib.JouError, imported when first asked for
        from .errors import JouError

        return JouError
    raise AttributeError(f"module 'jou_lib' has no attribute {name!r}")
