"""NMEA GGA sentences and NavSatFix tables → positions: published sentences, checksums, split and
concatenated messages, fix-quality drops, the UTC day at midnight, jumps, bad ranges, NaN covariance."""

from __future__ import annotations

from functools import reduce
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jou_lib.errors import JouError
from jou_lib.io import bags
from jou_lib.io.formats import navsat, nmea

DAY_NS = 86_400 * 10**9
T0 = 19_700 * DAY_NS + 12 * 3600 * 10**9  # noon UTC of a day in 2023
# Published examples (NMEA 0183 references; their checksums as printed there)
PUBLISHED = ["$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47",
             "$GPGGA,092750.000,5321.6802,N,00630.3372,W,1,8,1.03,61.7,M,55.2,M,,*76"]  # fmt: skip


def _gga(t_s: float, lat: float, lon: float, quality: int = 4, talker: str = "GN") -> str:
    """A GGA sentence (written independently of the parser: format, then the XOR checksum)."""
    h, rem = divmod(t_s % 86_400, 3600)
    m, s = divmod(rem, 60)
    la, lo = abs(lat), abs(lon)
    body = (f"{talker}GGA,{int(h):02d}{int(m):02d}{s:05.2f},{int(la):02d}{(la % 1) * 60:010.7f},{'NS'[int(lat < 0)]},"
            f"{int(lo):03d}{(lo % 1) * 60:010.7f},{'EW'[int(lon < 0)]},{quality},14,0.7,400.0,M,47.5,M,1.0,0001")
    return f"${body}*{reduce(lambda x, c: x ^ ord(c), body, 0):02X}"


def _run(n: int = 100, quality: list[int] | None = None) -> tuple[pd.DataFrame, np.ndarray, np.ndarray]:
    """A robot at 1 m/s north-east-ish at 10 Hz: its sentences (one per message) and true lat/lon."""
    t = np.arange(n) * 0.1
    lat, lon = 47.3 + t * 6.4e-6, 8.5 + t * 4.7e-6
    q = quality or [4] * n
    stamps = T0 + np.round(t * 1e9).astype(np.int64)
    text = [_gga(12 * 3600 + ti, a, o, qi) for ti, a, o, qi in zip(t, lat, lon, q, strict=True)]
    return pd.DataFrame({"stamp_ns": stamps, "time_ns": stamps + 70_000_000, "sentence": text}), lat, lon


def test_published_sentences_parse_and_check() -> None:
    for s in PUBLISHED:
        assert nmea.nmea_checksum_ok(s)
    g = nmea.parse_gga(PUBLISHED[0])
    assert (g.utc_s, g.quality, g.satellites, g.hdop) == (12 * 3600 + 35 * 60 + 19, 1, 8, 0.9)
    assert g.lat_deg == pytest.approx(48 + 7.038 / 60, abs=1e-12) and g.lon_deg == pytest.approx(11 + 31 / 60, abs=1e-12)
    assert g.altitude_m == pytest.approx(545.4 + 46.9)
    g = nmea.parse_gga(PUBLISHED[1])
    assert g.lat_deg == pytest.approx(53 + 21.6802 / 60) and g.lon_deg == pytest.approx(-(6 + 30.3372 / 60))


def test_positions_are_the_written_ones() -> None:
    df, lat, lon = _run()
    got = nmea.gga_positions(df)
    assert got.dropped == {} and len(got.table) == 100 and not got.table["jump"].any()
    np.testing.assert_allclose(got.table["latitude"], lat, atol=1e-9)  # 7 decimals of minutes: 2e-10 deg
    np.testing.assert_allclose(got.table["longitude"], lon, atol=1e-9)
    assert (got.table["utc_ns"] == df["stamp_ns"]).all()  # stamps at the sentences' own UTC here


def test_bad_checksums_are_dropped_and_counted() -> None:
    df, _, _ = _run()
    for i in (3, 50):
        s = df.at[i, "sentence"]
        df.at[i, "sentence"] = s[:-2] + f"{(int(s[-2:], 16) + 1) % 256:02X}"
    df.at[7, "sentence"] = df.at[7, "sentence"].replace(",14,", ",15,")  # a changed field, the old checksum
    got = nmea.gga_positions(df)
    assert got.dropped == {"bad checksum": 3} and len(got.table) == 97
    assert "97 fixes kept; dropped: 3 bad checksum" == got.summary()


def test_split_and_concatenated_sentences() -> None:
    df, lat, _ = _run(10)
    s4, s5, s6 = df.at[4, "sentence"], df.at[5, "sentence"], df.at[6, "sentence"]
    rmc = "$GPRMC,120000.40,A,4718.00,N,00830.00,E,0.0,0.0,010123,,,A*00"
    texts = df["sentence"].tolist()
    texts[4], texts[5] = s4[:20], s4[20:]  # split over two messages
    texts[6] = s5 + "\r\n" + s6  # two in one
    df["sentence"] = texts
    df.loc[len(df)] = [df["stamp_ns"].iloc[-1] + 1, df["time_ns"].iloc[-1] + 1, rmc]
    got = nmea.gga_positions(df)
    assert got.dropped == {"bad checksum": 1}  # the RMC's made-up checksum; an RMC with a good one is "not GGA"
    assert len(got.table) == 10
    np.testing.assert_allclose(got.table["latitude"], lat, atol=1e-9)
    assert got.table["stamp_ns"].iloc[4] == df["stamp_ns"].iloc[4]  # the stamp where the sentence began


def test_a_sentence_cut_off_is_counted() -> None:
    df, _, _ = _run(5)
    df.at[2, "sentence"] = df.at[2, "sentence"][:30]  # never completed: the next message starts anew
    df.at[4, "sentence"] = "0.7,400.0*00"  # a fragment with nothing before it to continue... after a whole one
    got = nmea.gga_positions(df)
    assert got.dropped == {"incomplete": 1, "fragment": 1} and len(got.table) == 3


def test_rtk_fixed_then_float_then_none() -> None:
    q = [4] * 40 + [5] * 30 + [0] * 10 + [4] * 20
    df, _, _ = _run(100, q)
    # quality 0 sentences carry empty fields in practice
    for i in range(70, 80):
        body = df.at[i, "sentence"][1:-3].split(",")
        body[2:6] = ["", "", "", ""]
        body = ",".join(body)
        df.at[i, "sentence"] = f"${body}*{reduce(lambda x, c: x ^ ord(c), body, 0):02X}"
    fixed = nmea.gga_positions(df)
    assert fixed.dropped == {"quality 5 (RTK float)": 30, "quality 0 (no fix)": 10} and len(fixed.table) == 60
    both = nmea.gga_positions(df, accept_float=True)
    assert both.dropped == {"quality 0 (no fix)": 10} and sorted(set(both.table["quality"])) == [4, 5]


def test_a_50_m_jump_is_flagged_not_accepted_silently() -> None:
    df, lat, lon = _run()
    df.at[60, "sentence"] = _gga(12 * 3600 + 6.0, lat[60] + 50 / 111_000, lon[60])  # 50 m north, then back
    got = nmea.gga_positions(df)
    assert np.flatnonzero(got.table["jump"]).tolist() == [60]
    assert got.summary().endswith("1 flagged as jumps (steps far beyond the median step)")


@pytest.mark.parametrize(("stamp_tod_s", "gga_tod_s", "day_shift"), [
    (0.5, 86_399.8, -1),  # stamped just after midnight, the sentence of 23:59:59.8: the day before
    (86_399.9, 0.2, +1),  # stamped just before midnight, the sentence of 00:00:00.2: the day after
    (43_200.0, 43_200.0, 0),
])  # fmt: skip
def test_utc_day_at_midnight(stamp_tod_s: float, gga_tod_s: float, day_shift: int) -> None:
    day0 = 19_700 * DAY_NS
    stamp = day0 + int(stamp_tod_s * 1e9)
    df = pd.DataFrame({"stamp_ns": [stamp], "time_ns": [stamp], "sentence": [_gga(gga_tod_s, 47.3, 8.5)]})
    got = nmea.gga_positions(df).table
    assert got["utc_ns"].iloc[0] == day0 + day_shift * DAY_NS + round(gga_tod_s * 1e9)
    assert abs(got["utc_ns"].iloc[0] - stamp) < 10**9  # never a day off


def test_out_of_range_and_swapped_are_malformed() -> None:
    df, _, _ = _run(6)
    body = "GNGGA,120000.30,9130.0000000,N,00830.0000000,E,4,14,0.7,400.0,M,47.5,M,1.0,0001"  # latitude 91.5
    df.at[3, "sentence"] = f"${body}*{reduce(lambda x, c: x ^ ord(c), body, 0):02X}"
    body = "GNGGA,120000.40,00830.0000000,N,4718.0000000,E,4,14,0.7,400.0,M,47.5,M,1.0,0001"  # swapped
    df.at[4, "sentence"] = f"${body}*{reduce(lambda x, c: x ^ ord(c), body, 0):02X}"
    got = nmea.gga_positions(df)
    assert got.dropped == {"malformed GGA": 2} and len(got.table) == 4


def test_a_fix_of_another_place_is_refused() -> None:
    df, _, _ = _run(6)
    df.at[5, "sentence"] = _gga(12 * 3600 + 0.5, 56.3, 8.5)  # 1000 km north
    with pytest.raises(JouError, match=r"^run\.bag: /nmea: fix 5 .* farther than 100 km"):
        nmea.gga_positions(df, where="run.bag: /nmea")


def _fix_table(n: int = 50) -> pd.DataFrame:
    t = np.arange(n) * 0.1
    st = T0 + np.round(t * 1e9).astype(np.int64)
    df = pd.DataFrame({"stamp_ns": st, "latitude": 47.3 + t * 6.4e-6, "longitude": 8.5 + t * 4.7e-6,
                       "altitude": np.full(n, 450.0), "status": np.full(n, 2, np.int8), "cov_ee": 1e-4, "cov_nn": 1e-4,
                       "cov_uu": 4e-4, "covariance_type": np.full(n, 2, np.uint8)})  # fmt: skip
    return df


def test_navsatfix_through_a_bag_nan_covariance_and_no_fix(tmp_path: Path) -> None:
    df = _fix_table()
    df.loc[10:12, "cov_ee"] = np.nan  # a driver that fills NaN
    df.loc[20:24, "status"] = -1
    df.loc[30, "cov_nn"] = 0.09  # 30 cm
    bags.write_bag(tmp_path / "fix.bag", {"/gps/fix": ("sensor_msgs/msg/NavSatFix", df)})
    table = bags.read_topic(tmp_path / "fix.bag", "/gps/fix")
    got = navsat.navsat_positions(table, max_sigma_m=0.05, where="fix.bag: /gps/fix")
    assert got.dropped == {"status -1 (no fix)": 5, "covariance NaN or negative": 3, "sigma above 0.05 m": 1}
    assert len(got.table) == 41 and np.allclose(got.table["sigma_h_m"], 0.01)
    assert not got.table["jump"].any()


def test_navsatfix_unknown_covariance_is_ignored() -> None:
    df = _fix_table()
    df["covariance_type"] = np.uint8(0)
    df["cov_ee"] = np.nan
    df["time_ns"] = df["stamp_ns"]
    got = navsat.navsat_positions(df, max_sigma_m=0.05)
    assert got.dropped == {} and len(got.table) == 50 and got.table["sigma_h_m"].isna().all()


def test_sentences_through_a_bag_and_its_export(tmp_path: Path) -> None:
    """nmea_msgs/Sentence written, read back (one sentence split, two in one message), exported."""
    df, lat, _ = _run(8)
    texts = df["sentence"].tolist()
    texts[2], texts[3] = texts[2][:25], texts[2][25:] + "\r\n" + texts[3]
    df["sentence"] = texts
    df.attrs["frame_id"] = "gps"
    bags.write_bag(tmp_path / "nmea.bag", {"nmea_sentence": ("nmea_msgs/msg/Sentence", df)})
    table = bags.read_topic(tmp_path / "nmea.bag", "nmea_sentence")
    assert table["sentence"].tolist() == texts and table.attrs["frame_id"] == "gps"
    assert (table["time_ns"] == df["time_ns"]).all() and (table["stamp_ns"] == df["stamp_ns"]).all()
    got = nmea.gga_positions(table)
    assert got.dropped == {} and np.allclose(got.table["latitude"], lat, atol=1e-9)
    (path,) = bags.export_bag(tmp_path / "nmea.bag", tmp_path / "out", fmt="parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(path), table)
