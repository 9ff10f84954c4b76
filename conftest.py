"""pytest (``make test``): the pinned floating-point environment of the report (jou_lib.fpenv), set
before numpy loads, so the notebook kernels nbval starts compute as ``make report`` did."""

import signal

from jou_lib.fpenv import apply_pinned_environment

apply_pinned_environment(override=True)  # the caller's values replaced, as make report does

# The signal tests send SIGINT and SIGHUP to the commands they start, which inherit this process's
# dispositions: run in the background of a script (``make test &``, nohup), both arrive ignored, and
# jou keeps an ignored signal ignored (as a user's nohup asks). The suite starts from the defaults.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
if signal.getsignal(signal.SIGHUP) is signal.SIG_IGN:
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


#: The files whose tests take longest, longest first (make test's profile, ``--durations``). pytest-xdist
#: (``--dist loadfile``) hands a worker one file at a time in collection order, so these are put first
#: and the short files fill in at the end; otherwise the order is pytest's (a file's tests, a
#: notebook's cells, keep theirs).
SLOW_FIRST = (
    "notebooks/05_model_validation.ipynb",
    "tests/test_session_coverage.py",
    "tests/test_position_coverage.py",
    "tests/test_notebook03_own_data.py",
    "tests/test_examples.py",
    "notebooks/03_error_statistics.ipynb",
    "tests/test_calibrate_referee.py",
    "tests/test_detlinalg.py",
    "notebooks/01_sensor_characterization.ipynb",
    "tests/test_docs.py",
    "notebooks/02_vive_vs_leica.ipynb",
    "tests/test_faults.py",
    "tests/test_calibrate.py",
    "tests/test_topic_names.py",
    "tests/test_validation.py",
    "notebooks/06_real_robots.ipynb",
    "tests/test_determinism.py",
    "tests/test_annotate.py",
    "tests/test_validation_fair.py",
    "tests/test_groups.py",
    "notebooks/04_quadratic_fit.ipynb",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {path: k for k, path in enumerate(SLOW_FIRST)}
    root = config.rootpath
    items.sort(key=lambda item: rank.get(item.path.relative_to(root).as_posix(), len(rank)))  # stable
