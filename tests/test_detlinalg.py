"""jou_lib.core.detlinalg against numpy/LAPACK (the oracle, to round-off), and what the simulators and
jou extract/stats/fit write bit-identical whatever OpenBLAS kernel and thread count numpy runs with."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from jou_lib.core import detlinalg as D
from jou_lib.fpenv import apply_pinned_environment, pinned_environment

RNG = np.random.default_rng(20)


def test_matmul_is_numpy_matmul_with_its_broadcasting():
    for sa, sb in [((3, 3), (3, 3)), ((7, 3, 3), (7, 3, 3)), ((5, 3), (3, 3)), ((4, 1, 2, 3), (6, 3, 2)), ((3,), (3, 4)), ((2, 3), (3,)), ((3,), (3,))]:
        a, b = RNG.standard_normal(sa), RNG.standard_normal(sb)
        got, want = D.matmul(a, b), a @ b
        assert got.shape == want.shape
        assert np.allclose(got, want, rtol=1e-13, atol=1e-14)
    with pytest.raises(ValueError):
        D.matmul(np.ones((2, 3)), np.ones((2, 3)))
    with pytest.raises(ValueError):
        D.matmul(2.0, np.ones(3))


def test_matmul_sums_the_terms_in_order():
    a, b = RNG.standard_normal((50, 3)), RNG.standard_normal((3, 2))
    want = (a[:, 0, None] * b[0] + a[:, 1, None] * b[1]) + a[:, 2, None] * b[2]
    assert np.array_equal(D.matmul(a, b), want)  # bit for bit: the order is the definition


def test_det_of_2x2_and_3x3_stacks():
    for n in (2, 3):
        m = RNG.standard_normal((20, n, n))
        assert np.allclose(D.det(m), np.linalg.det(m), rtol=1e-12, atol=1e-13)
    with pytest.raises(ValueError):
        D.det(np.eye(4))


def test_eigh_against_lapack():
    for n in (2, 3, 4):
        for _ in range(50):
            a = RNG.standard_normal((n, n))
            S = a @ a.T if n != 4 else a + a.T  # PSD and indefinite
            lam, V = D.eigh(S)
            lam_ref, V_ref = np.linalg.eigh(S)
            scale = np.abs(lam_ref).max()
            assert np.allclose(lam, lam_ref, atol=1e-14 * scale)
            assert np.allclose(V.T @ V, np.eye(n), atol=1e-14)
            assert np.allclose((V * lam) @ V.T, S, atol=1e-13 * scale)
            assert np.allclose(np.abs(V.T @ V_ref), np.eye(n), atol=1e-9)  # the same eigenvectors up to sign
            assert np.all(np.abs(V).argmax(axis=0) == [int(np.argmax(np.abs(V[:, j]))) for j in range(n)])
            assert np.all(V[np.abs(V).argmax(axis=0), np.arange(n)] > 0)  # the sign rule
    lam, V = D.eigh(np.diag([3.0, 1.0, 2.0]))
    assert list(lam) == [1.0, 2.0, 3.0] and np.array_equal(np.abs(V), np.eye(3)[:, [1, 2, 0]])


def test_svd_against_lapack_full_and_rank_deficient():
    for shape in ((3, 3), (4, 3), (3, 2), (2, 2)):
        for _ in range(30):
            H = RNG.standard_normal(shape)
            U, s, Vt = D.svd(H)
            assert np.allclose(s, np.linalg.svd(H, compute_uv=False), rtol=1e-13)
            assert np.allclose((U * s) @ Vt, H, atol=1e-13)
            assert np.allclose(U.T @ U, np.eye(shape[1]), atol=1e-13) and np.allclose(Vt @ Vt.T, np.eye(shape[1]), atol=1e-13)
    # three centred points: rank 2; the third left singular vector is completed, orthonormal
    P = RNG.standard_normal((3, 3))
    H = (P - P.mean(axis=0)).T @ (P - P.mean(axis=0) + 0.1)
    U, s, Vt = D.svd(H)
    assert s[2] < 1e-14 * s[0] and np.allclose(U.T @ U, np.eye(3), atol=1e-13) and np.allclose((U * s) @ Vt, H, atol=1e-13)
    U, s, Vt = D.svd(np.zeros((3, 3)))
    assert np.array_equal(s, np.zeros(3)) and np.allclose(U.T @ U, np.eye(3))


def test_pinned_environment():
    assert pinned_environment("x86_64") == {
        "OPENBLAS_NUM_THREADS": "1", "OPENBLAS_CORETYPE": "Prescott", "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}
    assert pinned_environment("aarch64") == {"OPENBLAS_NUM_THREADS": "1"}  # other wheels: nothing x86 to pin
    env = {"OPENBLAS_CORETYPE": "Zen"}
    set_now = apply_pinned_environment(env)
    assert env["OPENBLAS_CORETYPE"] == "Zen" and "OPENBLAS_CORETYPE" not in set_now  # the caller's setting wins
    assert env["OPENBLAS_NUM_THREADS"] == "1" and set_now["OPENBLAS_NUM_THREADS"] == "1"
    env = {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1"}  # the report's runs replace a caller's kernels
    set_now = apply_pinned_environment(env, override=True)
    assert env == pinned_environment() and set_now == {k: v for k, v in pinned_environment().items() if k != "OPENBLAS_NUM_THREADS"}


def test_the_suite_runs_under_the_pinned_kernels_whatever_the_shell_set():
    """conftest replaces a shell's OpenBLAS kernels, as make report does, so nbval's kernels compute what the committed
    notebooks hold (a machine whose image set OPENBLAS_CORETYPE=Haswell made notebook 05 differ at 1e-9)."""
    code = "import conftest, os; print(os.environ['OPENBLAS_CORETYPE'], os.environ['NPY_DISABLE_CPU_FEATURES'])"
    env = {**os.environ, "OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": ""}
    pinned = pinned_environment()
    if "OPENBLAS_CORETYPE" not in pinned:
        pytest.skip("not an x86-64 machine: no kernels to pin")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout.split(maxsplit=1)  # fmt: skip
    assert out == [pinned["OPENBLAS_CORETYPE"], pinned["NPY_DISABLE_CPU_FEATURES"] + "\n"]


def test_the_jou_command_pins_the_environment_before_numpy_loads(monkeypatch):
    """entry.main sets the pinned variables the caller has not set, before the command line (and so numpy) loads."""
    import jou_lib.cli as cli
    from jou_lib import entry

    pinned = pinned_environment()
    for k in pinned:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")  # a caller's own choice is kept
    seen = {}
    monkeypatch.setattr(cli, "main", lambda argv=None: seen.update({k: os.environ.get(k) for k in pinned}) or 0)
    assert entry.main() == 0
    assert seen == {**pinned, "OPENBLAS_CORETYPE": "Haswell"}


def test_jou_extract_writes_the_pinned_bytes_from_an_unpinned_shell(tmp_path):
    """A user's shell sets none of the variables: `jou extract` still writes what it writes under the pin (on a CPU
    with AVX-512 NumPy's own exp/arctan2 moved the legs' last digits before the command pinned them)."""
    from jou_lib.io.formats.legs import write_legs
    from jou_lib.pipeline.extract import extract_legs

    bl = os.path.join("data", "sim", "uncertainty", "straight.baglist")
    env = {k: v for k, v in os.environ.items() if k not in pinned_environment()}
    subprocess.run([sys.executable, "-m", "jou_lib", "extract", bl, "--out", str(tmp_path / "cli.csv")], env=env,
                   check=True, capture_output=True)  # fmt: skip
    assert os.environ.get("NPY_DISABLE_CPU_FEATURES") == pinned_environment().get("NPY_DISABLE_CPU_FEATURES")  # conftest
    write_legs(extract_legs([bl]), tmp_path / "here.csv")
    assert (tmp_path / "cli.csv").read_bytes() == (tmp_path / "here.csv").read_bytes()


_PROBE = textwrap.dedent(
    """
    import hashlib, sys
    from pathlib import Path
    import numpy as np
    from jou_lib.core import detlinalg as D
    from jou_lib.models.physical import PhysicsParams
    from jou_lib.simulate import simulate_sensors, simulate_uncertainty, simulate_vive_leica

    def h(b):
        return hashlib.sha1(b).hexdigest()[:16]

    rng = np.random.default_rng(0)
    A, B = rng.standard_normal((2000, 3, 3)), rng.standard_normal((2000, 3, 3))
    S = D.matmul(A, np.swapaxes(A, 1, 2))  # not @: the inputs must be the same bits too
    print("control numpy @", h((A @ B).tobytes()))  # BLAS: differs between kernels
    print("matmul", h(D.matmul(A, B).tobytes()))
    print("eigh", h(b"".join(np.concatenate([x.ravel() for x in D.eigh(s)]).tobytes() for s in S[:200])))
    print("svd", h(b"".join(np.concatenate([x.ravel() for x in D.svd(a)]).tobytes() for a in A[:200])))
    out = Path(sys.argv[1])
    simulate_uncertainty(out / "u", seed=1, loops=5)
    import contextlib, io
    from jou_lib.cli import main  # and what jou extract, stats and fit write of it (full precision)
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["extract", *sorted(str(p) for p in (out / "u").glob("*.baglist")), "--out", str(out / "legs.csv")]) == 0
        assert main(["stats", str(out / "legs.csv"), "--out", str(out / "stats.csv")]) == 0
        assert main(["fit", str(out / "stats.csv"), "--out", str(out / "model.yaml")]) == 0
    simulate_uncertainty(out / "p", seed=5, physics=PhysicsParams(), loops=1)
    simulate_sensors(out / "s", seed=2)
    simulate_vive_leica(out / "v", seed=3)
    for f in sorted(out.rglob("*")):
        if f.is_file():
            print(f.relative_to(out).as_posix(), h(f.read_bytes()))
    """
)


def _probe(tmp_path, name, **env):
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "NPY_DISABLE_CPU_FEATURES")}
    out = tmp_path / name
    r = subprocess.run([sys.executable, "-c", _PROBE, str(out)], env={**base, **env}, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    return lines[0], lines[1:]


@pytest.mark.skipif(sys.platform != "linux", reason="OPENBLAS_CORETYPE is read by numpy's OpenBLAS on Linux wheels")
def test_simulators_and_the_pipeline_write_the_same_bytes_under_any_blas_kernel_and_thread_count(tmp_path):
    """The oracle is the run with this CPU's own kernel on this machine's threads; Prescott (SSE3, no
    FMA), Sandybridge (AVX, no FMA) and three threads must give the same bits, though numpy's own ``@``
    differs between them on most CPUs."""
    control, ref = _probe(tmp_path, "native")
    assert len(ref) > 20  # detlinalg's three lines and every file of the four simulations
    controls = {control}
    for name, env in (("prescott", {"OPENBLAS_CORETYPE": "Prescott"}), ("sandybridge", {"OPENBLAS_CORETYPE": "Sandybridge"}),
                      ("threads", {"OPENBLAS_NUM_THREADS": "3"})):  # fmt: skip
        c, got = _probe(tmp_path, name, **env)
        controls.add(c)
        assert got == ref, f"{name}: " + "; ".join(g for g, r in zip(got, ref) if g != r)
    assert len(controls) > 1, "no kernel changed numpy's @ here: the probe did not probe"
