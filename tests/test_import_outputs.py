"""Both outputs of every ``jou import`` are checked before any work and written all-or-nothing
(issue 20, item 1), and a Plaza ``.mat`` whose variables are not real numbers is a one-line error
naming the variable (items 6 and 8).

Failed before: ``--setup-out`` naming an input (the encoder log, the mocap export, the .mat)
replaced it with YAML, exit 0; ``--setup-out`` equal to ``--out`` replaced the new bag; a setup
that could not be written deleted the previous bag; a complex or text ground truth was cast
silently; a struct or cell array gave a traceback.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from _import_files import arc_ticks, known_trajectory, write_motive, write_ticks, write_tum, write_vicon, y_up

from _cli import one_error, unwritable_folder  # noqa: E402
from jou_lib.cli import main
from jou_lib.errors import JouError
from jou_lib.importers.arcs import integrate_arcs
from jou_lib.importers.plaza import read_plaza_mat
from jou_lib.importers.vicon import vicon_helical

ROOT = Path(__file__).resolve().parents[1]
TRIAL_0 = ROOT / "data" / "real" / "phil_turtlebot2_vicon" / "trial_0"
KINDS = ("turtlebot", "plaza", "ticks", "tum", "motive", "vicon")
WITH_SETUP = ("turtlebot", "plaza", "ticks", "tum")


def _plaza(path: Path) -> Path:
    from scipy.io import savemat

    n = 400
    t = 10.0 + 0.1 * np.arange(n)
    pose = integrate_arcs(np.full(n - 1, 0.3), np.full(n - 1, 0.01))
    savemat(path, {"GT": np.c_[t, pose], "DR": np.c_[t[1:], np.full(n - 1, 0.3), np.full(n - 1, 0.01)], "init_heading_offset": np.array([[0.0]])})
    return path


def _case(kind: str, d: Path) -> tuple[list[str], list[Path]]:
    """The command (without --out / --setup-out) and its input files, in a fresh folder."""
    d.mkdir(parents=True, exist_ok=True)
    if kind == "turtlebot":
        trial = d / "trial_0"
        shutil.copytree(TRIAL_0, trial)
        files = [next(trial.glob("kobuki_data_*.csv")), next(trial.glob("rio-data-*.csv")), trial / "mocap_export.csv"]
        return ["import", "turtlebot", str(trial)], files
    if kind == "plaza":
        m = _plaza(d / "P.mat")
        return ["import", "plaza", str(m)], [m]
    t, pos, rot, _ = known_trajectory(n=200, dt=0.02)
    P, Ry = y_up(pos, rot)
    if kind == "ticks":
        L, R = arc_ticks(200, 10, 14)
        f = write_ticks(d / "wheels.csv", [f"{0.02 * i:.2f}" for i in range(200)], L, R)
        m = write_motive(d / "take.csv", t, {"robot": (Ry.as_quat(), P)})
        return ["import", "ticks", str(f), "--ticks-per-rev", "1000", "--radius", "0.05", "--track", "0.3",
                "--reference", f"motive:{m}"], [f, m]  # fmt: skip
    if kind == "tum":
        a = write_tum(d / "odo.tum", [f"{100 + v:.2f}" for v in t], pos, rot.as_quat())
        b = write_tum(d / "ref.tum", [f"{100 + v:.2f}" for v in t], pos, rot.as_quat())
        return ["import", "tum", str(a), str(b)], [a, b]
    if kind == "motive":
        m = write_motive(d / "take.csv", t, {"robot": (Ry.as_quat(), P)})
        return ["import", "motive", str(m)], [m]
    v = write_vicon(d / "export.csv", np.arange(1, 201), vicon_helical(rot), pos * 1000)
    return ["import", "vicon", str(v)], [v]


def _run(argv, capsys) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def _temporaries(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def _snapshot(files) -> dict[Path, bytes]:
    return {f: f.read_bytes() for f in files}


@pytest.mark.parametrize("kind", KINDS)
def test_an_input_given_as_out_is_refused_and_kept(tmp_path, capsys, kind):
    argv, inputs = _case(kind, tmp_path / kind)
    before = _snapshot(inputs)
    for f in inputs:
        code, err = _run([*argv, "--out", f], capsys)
        if f.suffix == ".bag":
            one_error(code, err, "is also an input")
        else:  # not even named *.bag: refused before anything else
            one_error(code, err, str(f))
    assert _snapshot(inputs) == before


@pytest.mark.parametrize("kind", WITH_SETUP)
def test_an_input_given_as_setup_out_is_refused_and_kept(tmp_path, capsys, kind):
    argv, inputs = _case(kind, tmp_path / kind)
    before = _snapshot(inputs)
    bag = tmp_path / "run.bag"
    for f in inputs:
        one_error(*_run([*argv, "--out", bag, "--setup-out", f], capsys), str(f), "is also an input")
        link = tmp_path / "link.yaml"  # under another name: a symbolic link to the input
        link.unlink(missing_ok=True)
        link.symlink_to(f)
        one_error(*_run([*argv, "--out", bag, "--setup-out", link], capsys), "is also an input")
    assert _snapshot(inputs) == before and not bag.exists()


@pytest.mark.parametrize("kind", WITH_SETUP)
def test_setup_out_equal_to_out_is_refused(tmp_path, capsys, kind):
    argv, _ = _case(kind, tmp_path / kind)
    bag = tmp_path / "run.bag"
    one_error(*_run([*argv, "--out", bag, "--setup-out", bag], capsys), "is also the bag's output")
    assert not bag.exists()
    bag.write_bytes(b"the previous bag")
    one_error(*_run([*argv, "--out", bag, "--setup-out", tmp_path / "." / "run.bag"], capsys), "is also the bag's output")
    assert bag.read_bytes() == b"the previous bag"


@pytest.mark.parametrize("kind", WITH_SETUP)
def test_a_setup_that_cannot_be_written_keeps_the_previous_bag_and_the_reverse(tmp_path, capsys, kind):
    argv, _ = _case(kind, tmp_path / kind)
    ro = unwritable_folder()
    bag, setup = tmp_path / "out" / "run.bag", tmp_path / "out" / "run.yaml"
    bag.parent.mkdir()
    bag.write_bytes(b"the previous bag")
    setup.write_text("the previous setup\n")
    one_error(*_run([*argv, "--out", bag, "--setup-out", ro / "run.yaml"], capsys), str(ro / "run.yaml"))
    assert bag.read_bytes() == b"the previous bag"
    one_error(*_run([*argv, "--out", ro / "run.bag", "--setup-out", setup], capsys), str(ro / "run.bag"))
    assert setup.read_text() == "the previous setup\n"
    assert not _temporaries(tmp_path)
    # and when both can be written, both are new
    code, err = _run([*argv, "--out", bag, "--setup-out", setup], capsys)
    assert code == 0, err
    assert bag.read_bytes()[:13] == b"#ROSBAG V2.0\n" and setup.read_text().startswith("# Setup of run.bag")
    assert not _temporaries(tmp_path)


@pytest.mark.parametrize("kind", ["turtlebot", "plaza", "ticks", "tum"])
def test_a_failure_while_the_setup_is_written_leaves_both_outputs_as_they_were(tmp_path, capsys, monkeypatch, kind):
    """The bag is complete in its temporary folder when writing the setup fails (a full disk): neither
    is renamed into place."""
    argv, _ = _case(kind, tmp_path / kind)
    bag, setup = tmp_path / "run.bag", tmp_path / "run.yaml"
    bag.write_bytes(b"the previous bag")
    setup.write_text("the previous setup\n")
    import jou_lib.importers.setup_yaml as setup_yaml

    def full(*a, **k):  # the disk fills while the setup is written, after the bag is complete
        assert any(p.name == "run.bag" for p in _temporaries(tmp_path) for p in p.rglob("*")), "the bag is staged first"
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(setup_yaml, "setup_text", full)
    line = one_error(*_run([*argv, "--out", bag, "--setup-out", setup], capsys), "No space left on device")
    assert ".tmp" not in line
    assert bag.read_bytes() == b"the previous bag" and setup.read_text() == "the previous setup\n"
    assert not _temporaries(tmp_path)


@pytest.mark.parametrize(
    "value, what",
    [
        ("GT", "holds text"),
        (np.ones((5, 4)) + 1j, "holds complex numbers"),
        ({"t": np.ones(3)}, "holds a struct"),
        (np.array([[1.0, "x"]], dtype=object), "holds a cell array"),
    ],
)
@pytest.mark.parametrize("key", ["GT", "DR", "init_heading_offset"])
def test_a_mat_variable_that_is_not_real_numbers_is_an_error_naming_it(tmp_path, value, what, key):
    from scipy.io import loadmat, savemat

    m = loadmat(_plaza(tmp_path / "P.mat"))
    m[key] = value
    savemat(tmp_path / "P.mat", {k: v for k, v in m.items() if not k.startswith("__")})
    with pytest.raises(JouError) as ei:
        read_plaza_mat(tmp_path / "P.mat")
    assert ei.value.where == f"{tmp_path / 'P.mat'}: {key}" and what in ei.value.what


def test_a_heading_offset_of_several_values_is_refused(tmp_path):
    from scipy.io import loadmat, savemat

    m = loadmat(_plaza(tmp_path / "P.mat"))
    m["init_heading_offset"] = np.array([[0.0, math.pi]])
    savemat(tmp_path / "P.mat", {k: v for k, v in m.items() if not k.startswith("__")})
    with pytest.raises(JouError, match="expected one number"):
        read_plaza_mat(tmp_path / "P.mat")
