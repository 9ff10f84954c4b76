"""Tests of jou_lib.io.formats.legs: LEGS.csv round trip and its errors."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.errors import JouError
from jou_lib.io.formats.legs import LEG_COLUMNS, read_legs, write_legs

NS = 1_000_000_000

# --- LEGS.csv --------------------------------------------------------------------------------


def _legs_frame(rng, n=6) -> pd.DataFrame:
    rows = []
    for k in range(n):
        row = {c: rng.normal() for c in LEG_COLUMNS}
        row |= {"trajectory": "straight, \"q\"", "side": "LEFT", "baglist": "b.baglist", "bag": "a.bag",
                "leg": k + 1, "loop": k // 2 + 1, "direction": ("forward", "backward")[k % 2],
                "t_start_ns": 10**18 + k, "t_end_ns": 10**18 + k + 1, "imu_ok": bool(k % 3), "d0": 3.0,
                "session": "monday"}  # fmt: skip
        rows.append(row)
    df = pd.DataFrame(rows, columns=list(LEG_COLUMNS))
    df.loc[1, ["vive_x", "vive_y", "vive_theta"]] = np.nan
    return df


def test_legs_csv_round_trip(tmp_path):
    df = _legs_frame(np.random.default_rng(10))
    f = tmp_path / "out" / "LEGS.csv"
    write_legs(df, f)
    back = read_legs(f)
    pd.testing.assert_frame_equal(back, df, check_exact=True)
    assert back.attrs["source_files"] == ["LEGS.csv"]
    assert not [x for x in f.parent.iterdir() if x.name != "LEGS.csv"]  # no temporary left


def test_write_legs_atomic_on_error(tmp_path):
    df = _legs_frame(np.random.default_rng(11)).drop(columns=["e_x"])
    with pytest.raises(JouError, match="e_x"):
        write_legs(df, tmp_path / "LEGS.csv")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "edit, where, what",
    [
        (lambda t: t.replace("e_theta,", "e_thet,", 1), "header", "e_theta"),
        (lambda t: _field(t, 2, "e_x", "abc"), "row 2", "could not convert"),
        (lambda t: _field(t, 3, "e_y", "inf"), "row 3", "e_y is not finite"),
        (lambda t: _field(t, 1, "imu_ok", "maybe"), "row 1", "imu_ok"),
        (lambda t: _field(t, 4, "leg", "1.5"), "row 4", "invalid literal"),
        (lambda t: _field(t, 2, "side", "UP"), "row 2", "LEFT, RIGHT or empty"),
        (lambda t: _field(t, 3, "d0", "-3"), "row 3", "d0 must be > 0"),
        (lambda t: _field(t, 5, "direction", "sideways"), "row 5", "forward or backward"),
        (lambda t: t.rstrip("\n").rsplit(",", 1)[0] + "\n", "row 6", "fields"),
    ],
)
def test_read_legs_errors(tmp_path, edit, where, what):
    f = tmp_path / "LEGS.csv"
    write_legs(_legs_frame(np.random.default_rng(12)), f)
    f.write_text(edit(f.read_text()))
    with pytest.raises(JouError) as info:
        read_legs(f)
    assert info.value.where == f"{f}: {where}"
    assert what in info.value.what


def _field(text: str, row: int, col: str, value: str) -> str:
    import csv
    import io

    rows = list(csv.reader(io.StringIO(text)))
    rows[row][rows[0].index(col)] = value
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    return out.getvalue()


def test_read_legs_empty_and_missing(tmp_path):
    f = tmp_path / "LEGS.csv"
    with pytest.raises(JouError, match="no such file"):
        read_legs(f)
    f.write_text("# comment only\n")
    with pytest.raises(JouError, match="empty"):
        read_legs(f)
    f.write_text(",".join(LEG_COLUMNS) + "\n")
    with pytest.raises(JouError, match="no data rows"):
        read_legs(f)




def test_legs_without_d0_read_as_nan_and_raw_may_be_empty(tmp_path):
    """A LEGS.csv of an older jou (no d0) is read, d0 NaN; a setup without a raw odometry leaves
    the raw columns empty; the side is empty without triplets."""
    df = _legs_frame(np.random.default_rng(13))
    df.loc[:, ["raw_x", "raw_y", "raw_theta", "raw_e_x", "raw_e_y", "raw_e_theta"]] = np.nan
    df["side"] = ""
    f = tmp_path / "LEGS.csv"
    write_legs(df, f)
    pd.testing.assert_frame_equal(read_legs(f), df, check_exact=True)
    old = tmp_path / "old.csv"
    pd.read_csv(f, dtype=str, keep_default_na=False).drop(columns="d0").to_csv(old, index=False)
    back = read_legs(old)
    assert "d0" in back.columns and back["d0"].isna().all()
    pd.testing.assert_frame_equal(back.drop(columns="d0"), df.drop(columns="d0"), check_exact=True)
    older = tmp_path / "older.csv"  # before sessions: no session column, read as empty
    pd.read_csv(f, dtype=str, keep_default_na=False).drop(columns="session").to_csv(older, index=False)
    back = read_legs(older)
    assert (back["session"] == "").all()
    pd.testing.assert_frame_equal(back.drop(columns="session"), df.drop(columns="session"), check_exact=True)
