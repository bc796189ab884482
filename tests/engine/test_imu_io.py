"""IMU CSV parsing: units, columns, line-numbered errors, timestamp cleaning, gaps, fuzzing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine.imu.imu_io import (
    ImuFormatError,
    parse_imu_csv,
    recording_from_arrays,
)

G0_MPS2 = 9.80665  # CGPM standard gravity, independent of the module's constant


def _table(rng: np.random.Generator, n: int = 50, rate_hz: float = 100.0) -> np.ndarray:
    t = np.arange(n) / rate_hz + 3.0
    return np.column_stack((t, rng.normal(0, 1, (n, 3)), rng.normal(0, 50, (n, 3))))


def _csv(header: list[str], rows: np.ndarray, fmt: str = "{!r}") -> str:
    lines = [",".join(header)]
    lines += [",".join(fmt.format(float(v)) for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def test_default_columns_and_si_units_round_trip_exactly():
    rng = np.random.default_rng(0)
    tab = _table(rng)
    rec = parse_imu_csv(_csv(["t_s", "ax", "ay", "az", "gx", "gy", "gz"], tab))
    np.testing.assert_array_equal(rec.t_s, tab[:, 0])
    np.testing.assert_array_equal(rec.accel_mps2, tab[:, 1:4])
    np.testing.assert_array_equal(rec.gyro_radps, tab[:, 4:7])
    assert rec.n_samples == 50
    assert rec.sample_rate_hz == pytest.approx(100.0, rel=1e-9)
    assert rec.duration_s == pytest.approx(0.49, rel=1e-12)
    np.testing.assert_array_equal(rec.lines, np.arange(2, 52))
    assert rec.gaps == [] and rec.dropped_lines == []


def test_units_g_and_deg_per_s_are_converted_to_si():
    rng = np.random.default_rng(1)
    tab = _table(rng)
    rec = parse_imu_csv(
        _csv(["t_s", "ax", "ay", "az", "gx", "gy", "gz"], tab), accel_units="g", gyro_units="deg/s"
    )
    np.testing.assert_allclose(rec.accel_mps2, tab[:, 1:4] * G0_MPS2, rtol=1e-15)
    np.testing.assert_allclose(rec.gyro_radps, np.deg2rad(tab[:, 4:7]), rtol=1e-15)


def test_custom_column_names_in_any_order_with_extra_columns_and_bom():
    rng = np.random.default_rng(2)
    tab = _table(rng, 30)
    # columns shuffled, one unused column, spaces around names, a UTF-8 BOM, CRLF line ends
    order = [6, 0, 3, 7, 1, 5, 2, 4]
    names = ["time", "accX", "accY", "accZ", "gyrX", "gyrY", "gyrZ", "temperature"]
    full = np.column_stack((tab, rng.normal(20, 1, 30)))
    text = _csv([f" {names[i]} " for i in order], full[:, order]).replace("\n", "\r\n")
    rec = parse_imu_csv(
        ("\ufeff" + text).encode("utf-8"),
        time_col="time",
        accel_cols="accX,accY,accZ",
        gyro_cols=["gyrX", "gyrY", "gyrZ"],
    )
    np.testing.assert_array_equal(rec.t_s, tab[:, 0])
    np.testing.assert_array_equal(rec.accel_mps2, tab[:, 1:4])
    np.testing.assert_array_equal(rec.gyro_radps, tab[:, 4:7])


def _good_text(n: int = 30) -> list[str]:
    rng = np.random.default_rng(3)
    return _csv(["t_s", "ax", "ay", "az", "gx", "gy", "gz"], _table(rng, n)).splitlines()


@pytest.mark.parametrize(
    ("line_no", "replacement", "message"),
    [
        (7, "0.05,1,2,x,4,5,6", "line 7: column 'az' is not a number: 'x'"),
        (9, "0.07,1,2,3,nan,5,6", "line 9: column 'gx' is not finite"),
        (12, "0.1,1,inf,3,4,5,6", "line 12: column 'ay' is not finite"),
        (4, "0.02,1,2", "line 4: 3 field(s), expected at least 7"),
        (5, "0.03,1,2,3,4,5,", "line 5: column 'gz' is not a number: ''"),
    ],
)
def test_bad_values_are_rejected_naming_the_line(line_no, replacement, message):
    lines = _good_text()
    lines[line_no - 1] = replacement
    with pytest.raises(ImuFormatError) as exc:
        parse_imu_csv("\n".join(lines))
    assert message in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_missing_columns_and_bad_options_are_rejected():
    lines = _good_text()
    lines[0] = "t_s,ax,ay,az,gx,gy,gyro_z"
    with pytest.raises(ImuFormatError, match=r"line 1: missing column\(s\) gz"):
        parse_imu_csv("\n".join(lines))
    with pytest.raises(ImuFormatError, match="missing column"):
        parse_imu_csv("\n".join(_good_text()), time_col="time")
    with pytest.raises(ImuFormatError, match="unknown accelerometer unit 'mg'"):
        parse_imu_csv("\n".join(_good_text()), accel_units="mg")
    with pytest.raises(ImuFormatError, match="unknown gyroscope unit"):
        parse_imu_csv("\n".join(_good_text()), gyro_units="rpm")
    with pytest.raises(ImuFormatError, match="three comma-separated names"):
        parse_imu_csv("\n".join(_good_text()), accel_cols="ax,ay")
    with pytest.raises(ImuFormatError, match="empty"):
        parse_imu_csv("\n\n")
    with pytest.raises(ImuFormatError, match="not UTF-8"):
        parse_imu_csv(b"t_s,ax\n\xff\xfe\n")


def test_too_few_samples():
    with pytest.raises(ImuFormatError, match="too few samples: 19 data row"):
        parse_imu_csv("\n".join(_good_text(19)))
    assert parse_imu_csv("\n".join(_good_text(20))).n_samples == 20


def test_blank_lines_are_skipped_and_do_not_shift_line_numbers():
    lines = _good_text()
    lines.insert(5, "")  # the old line 6 becomes line 7
    lines[10] = "0.1,1,2,oops,4,5,6"  # physical line 11
    with pytest.raises(ImuFormatError, match="line 11: column 'az'"):
        parse_imu_csv("\n".join(lines))


def test_repeated_and_backward_timestamps_dropped_or_rejected():
    rng = np.random.default_rng(4)
    tab = _table(rng, 40)
    tab[10, 0] = tab[9, 0]  # repeat (line 12)
    tab[20, 0] = tab[17, 0]  # steps back (line 22)
    tab[21, 0] = tab[18, 0] + 1e-4  # still not after the last kept one (19) -> dropped (line 23)
    text = _csv(["t_s", "ax", "ay", "az", "gx", "gy", "gz"], tab)
    rec = parse_imu_csv(text)
    assert rec.dropped_lines == [12, 22, 23]
    expected = np.delete(np.arange(40), [10, 20, 21])
    np.testing.assert_array_equal(rec.t_s, tab[expected, 0])
    np.testing.assert_array_equal(rec.accel_mps2, tab[expected, 1:4])
    np.testing.assert_array_equal(rec.lines, expected + 2)
    assert np.all(np.diff(rec.t_s) > 0)
    with pytest.raises(ImuFormatError, match=r"line 12: timestamp .* is not after the previous"):
        parse_imu_csv(text, on_bad_time="reject")


def test_gaps_are_reported_with_line_and_duration():
    rng = np.random.default_rng(5)
    tab = _table(rng, 60, rate_hz=200.0)
    tab[30:, 0] += 0.5  # half a second missing before the sample on line 32
    tab[45:, 0] += 0.008  # an interval of 2.6 periods: under the 3-period gap factor
    rec = parse_imu_csv(_csv(["t_s", "ax", "ay", "az", "gx", "gy", "gz"], tab))
    assert len(rec.gaps) == 1
    gap = rec.gaps[0]
    assert gap.line == 32
    assert gap.duration_s == pytest.approx(0.505, abs=1e-12)
    assert gap.t_start_s == pytest.approx(tab[29, 0], abs=0)
    assert rec.sample_period_s == pytest.approx(0.005, rel=1e-9)


def test_fast_and_row_by_row_parsers_agree():
    """Plain files take numpy's parser; CRLF, quotes or blank lines take the csv-module path.
    Both must give the same samples, lines and dropped rows."""
    rng = np.random.default_rng(6)
    tab = _table(rng, 80)
    tab[30, 0] = tab[29, 0]  # a repeated stamp, dropped on both paths
    plain = _csv(["t_s", "ax", "ay", "az", "gx", "gy", "gz"], tab)
    recs = [
        parse_imu_csv(text)
        for text in (plain, plain.replace("\n", "\r\n"), plain.replace("t_s,", '"t_s",', 1))
    ]
    for rec in recs[1:]:
        np.testing.assert_array_equal(rec.t_s, recs[0].t_s)
        np.testing.assert_array_equal(rec.accel_mps2, recs[0].accel_mps2)
        np.testing.assert_array_equal(rec.gyro_radps, recs[0].gyro_radps)
        np.testing.assert_array_equal(rec.lines, recs[0].lines)
        assert rec.dropped_lines == recs[0].dropped_lines == [32]


def test_recording_from_arrays_validates():
    t = np.arange(30) * 0.01
    a = np.zeros((30, 3))
    rec = recording_from_arrays(t, a, a)
    assert rec.n_samples == 30 and rec.lines[0] == 2
    with pytest.raises(ImuFormatError):
        recording_from_arrays(t[::-1], a, a)
    with pytest.raises(ImuFormatError):
        recording_from_arrays(t, a[:5], a)
    bad = a.copy()
    bad[3, 1] = math.nan
    with pytest.raises(ImuFormatError):
        recording_from_arrays(t, bad, a)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet=st.sampled_from(list("t_saxyzg,0123456789.-e \nnaif")), max_size=400))
def test_fuzz_only_format_errors_escape(text):
    """Any text either parses into a clean recording or raises ImuFormatError (never anything
    else), and a parsed recording always holds finite values with increasing times."""
    try:
        rec = parse_imu_csv("t_s,ax,ay,az,gx,gy,gz\n" + text, min_samples=1)
    except ImuFormatError:
        return
    assert np.all(np.diff(rec.t_s) > 0)
    assert np.isfinite(rec.accel_mps2).all() and np.isfinite(rec.gyro_radps).all()
    assert rec.accel_mps2.shape == (rec.n_samples, 3)
