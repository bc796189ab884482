"""Parsing of raw foot-mounted IMU recordings (CSV) into SI arrays for the ZUPT-aided INS.

The format: one header row naming the columns, then one row per sample with the time in seconds,
three accelerometer and three gyroscope axes (sensor frame). Column names and units are chosen by
the caller (the upload form or the CLI); everything is converted to m/s^2 and rad/s here, so the
filter in `app.engine.imu.zupt` only sees SI units. Bad input raises `ImuFormatError` naming the line.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field

import numpy as np

from app.engine.cancel import CancelCheck, check

STANDARD_GRAVITY_MPS2 = 9.80665  # 1 g, used to convert accelerometers reporting in g
ACCEL_UNITS = {"m/s^2": 1.0, "m/s2": 1.0, "g": STANDARD_GRAVITY_MPS2}
GYRO_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
DEFAULT_TIME_COL = "t_s"
DEFAULT_ACCEL_COLS = ("ax", "ay", "az")
DEFAULT_GYRO_COLS = ("gx", "gy", "gz")
MIN_SAMPLES = 20  # fewer cannot hold the static interval the attitude initialisation needs
GAP_FACTOR = 3.0  # an interval longer than this many nominal sample periods may be a gap (_find_gaps)
MAX_RATE_HZ = 100_000.0


class ImuFormatError(ValueError):
    """The IMU recording cannot be used; the message names the offending line where there is one."""


@dataclass(frozen=True)
class Gap:
    """A hole in the timestamps: the sample on `line` came `duration_s` after the previous one."""

    line: int
    t_start_s: float
    duration_s: float


@dataclass
class ImuRecording:
    """A parsed recording in SI units: increasing times, specific force and angular rate."""

    t_s: np.ndarray  # (N,) seconds
    accel_mps2: np.ndarray  # (N, 3) specific force in the sensor frame
    gyro_radps: np.ndarray  # (N, 3) angular rate in the sensor frame
    lines: np.ndarray  # (N,) the CSV line (1-based, header = 1) each sample came from
    dropped_lines: list[int] = field(default_factory=list)  # repeated / non-increasing times
    gaps: list[Gap] = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return int(self.t_s.size)

    @property
    def sample_period_s(self) -> float:
        """Nominal sample period: the median interval between timestamps (robust to jitter)."""
        return float(np.median(np.diff(self.t_s)))

    @property
    def sample_rate_hz(self) -> float:
        return 1.0 / self.sample_period_s

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


def _split_cols(cols: str | tuple[str, ...] | list[str], what: str) -> tuple[str, str, str]:
    """Accept `"ax,ay,az"` or a sequence of three names."""
    if isinstance(cols, str):
        names = [c.strip() for c in cols.split(",")]
    else:
        names = [str(c).strip() for c in cols]
    if len(names) != 3 or not all(names):
        raise ImuFormatError(f"{what} columns must be three comma-separated names, got {cols!r}")
    return names[0], names[1], names[2]


def _unit_scale(unit: str, table: dict[str, float], what: str) -> float:
    try:
        return table[unit]
    except KeyError:
        choices = ", ".join(sorted(table))
        raise ImuFormatError(f"unknown {what} unit {unit!r} (choose from {choices})") from None


#: rows converted (slow parser) between two looks at ``cancelled``, and bytes parsed (fast parser):
#: each a small fraction of a second
CHUNK_ROWS = 20_000
CHUNK_BYTES = 2 * 1024 * 1024


def _to_float_rows(
    rows: list[list[str]], line_nos: list[int], names: list[str], cancelled: CancelCheck = None
) -> np.ndarray:
    """Convert the selected string fields to floats; on failure find and name the first bad line."""
    try:
        parts = []
        for start in range(0, len(rows), CHUNK_ROWS):
            check(cancelled)
            parts.append(np.array(rows[start : start + CHUNK_ROWS], dtype=np.float64))
        values = np.concatenate(parts) if len(parts) != 1 else parts[0]
    except ValueError:
        for row, line in zip(rows, line_nos, strict=True):
            for name, text in zip(names, row, strict=True):
                try:
                    float(text)
                except ValueError:
                    raise ImuFormatError(f"line {line}: column {name!r} is not a number: {text!r}") from None
        raise  # pragma: no cover - np.array failed for a reason float() accepts
    return values


def _clean_times(t_s: np.ndarray, lines: np.ndarray, on_bad_time: str) -> tuple[np.ndarray, list[int]]:
    """Indices of the samples to keep so that time strictly increases, and the dropped lines.

    A sample is dropped when its time is not later than the last kept one (repeats and steps
    backwards), which keeps the earliest reading of every repeated stamp.
    """
    if on_bad_time not in ("drop", "reject"):
        raise ImuFormatError(f"on_bad_time must be 'drop' or 'reject', got {on_bad_time!r}")
    bad_step = np.flatnonzero(np.diff(t_s) <= 0.0) + 1
    if bad_step.size == 0:
        return np.arange(t_s.size), []
    if on_bad_time == "reject":
        i = int(bad_step[0])
        raise ImuFormatError(
            f"line {lines[i]}: timestamp {t_s[i]!r} s is not after the previous one "
            f"({t_s[i - 1]!r} s on line {lines[i - 1]})"
        )
    keep = t_s > np.concatenate(([-np.inf], np.maximum.accumulate(t_s)[:-1]))
    return np.flatnonzero(keep), [int(x) for x in lines[~keep]]


#: samples on either side of a long interval whose clock offsets tell a gap from jitter
GAP_CONTEXT_SAMPLES = 16


def _find_gaps(t_s: np.ndarray, lines: np.ndarray, gap_factor: float) -> list[Gap]:
    """The intervals longer than ``gap_factor`` nominal periods T after which the clock stays late.

    Jitter is not a gap: the offset of each stamp from its place on the nominal clock (t_k - k T)
    wanders around one level, so a late stamp is followed by early-looking intervals. A gap of G
    seconds moves that level by G - T for good: the median offset of the
    :data:`GAP_CONTEXT_SAMPLES` stamps after the interval exceeds that of the ones before by more
    than (gap_factor - 1) T. The two stamps of the interval itself are left out of both medians
    (a long interval is, by its choice, a late stamp after an early one).
    """
    dt_s = np.diff(t_s)
    if dt_s.size == 0:
        return []
    lag = min(64, dt_s.size)  # the clock's period: robust to jitter (averaged over the lag) and gaps
    period_s = float(np.median((t_s[lag:] - t_s[:-lag]) / lag))
    big = np.flatnonzero(dt_s > gap_factor * period_s)
    if big.size == 0:
        return []
    offset_s = t_s - np.arange(t_s.size) * period_s
    m = GAP_CONTEXT_SAMPLES

    def level(a: int, b: int, fallback: int) -> float:
        return float(np.median(offset_s[a:b])) if b > a else float(offset_s[fallback])

    real = [
        i
        for i in big.tolist()
        if level(i + 2, i + 2 + m, i + 1) - level(max(0, i - m), i, i) > (gap_factor - 1.0) * period_s
    ]
    return [Gap(int(lines[i + 1]), float(t_s[i]), float(dt_s[i])) for i in real]


def parse_imu_csv(
    data: str | bytes,
    *,
    time_col: str | None = DEFAULT_TIME_COL,
    rate_hz: float | None = None,
    accel_cols: str | tuple[str, ...] | list[str] = DEFAULT_ACCEL_COLS,
    gyro_cols: str | tuple[str, ...] | list[str] = DEFAULT_GYRO_COLS,
    accel_units: str = "m/s^2",
    gyro_units: str = "rad/s",
    on_bad_time: str = "drop",
    min_samples: int = MIN_SAMPLES,
    gap_factor: float = GAP_FACTOR,
    cancelled: CancelCheck = None,
) -> ImuRecording:
    """Parse an IMU CSV (text or bytes) into an `ImuRecording` in SI units.

    `accel_units` is "m/s^2" or "g", `gyro_units` "rad/s" or "deg/s"; timestamps are seconds.
    With `rate_hz` the times are the sample index over the rate (a file without a time column; a
    time column, if any, is then not read).
    Rows whose time does not increase are dropped (`on_bad_time="drop"`, listed in
    `dropped_lines`) or rejected (`"reject"`). Raises `ImuFormatError` (a `ValueError`) for missing
    columns, non-numeric, NaN or infinite values, short rows and too few samples, naming the line.
    ``cancelled`` is asked every :data:`CHUNK_BYTES` or :data:`CHUNK_ROWS` of the body (raises
    :class:`app.engine.cancel.Cancelled`).
    """
    if isinstance(data, bytes):
        try:
            data = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise ImuFormatError(f"the recording is not UTF-8 text ({exc.reason})") from None
    elif data.startswith("\ufeff"):
        data = data[1:]
    acc_names = _split_cols(accel_cols, "accelerometer")
    gyr_names = _split_cols(gyro_cols, "gyroscope")
    acc_scale = _unit_scale(accel_units, ACCEL_UNITS, "accelerometer")
    gyr_scale = _unit_scale(gyro_units, GYRO_UNITS, "gyroscope")

    reader = csv.reader(io.StringIO(data))
    try:
        header = next(reader, None)
        while header is not None and not any(h.strip() for h in header):
            header = next(reader, None)
    except csv.Error as exc:
        raise ImuFormatError(f"line {reader.line_num}: not a valid CSV header ({exc})") from None
    if header is None:
        raise ImuFormatError("the recording is empty: expected a header row")
    header_line = reader.line_num
    header = [h.strip() for h in header]
    if rate_hz is not None and not (math.isfinite(rate_hz) and 0.1 <= rate_hz <= MAX_RATE_HZ):
        raise ImuFormatError(f"rate_hz must be between 0.1 and {MAX_RATE_HZ:g} Hz, got {rate_hz!r}")
    if rate_hz is None and not time_col:
        raise ImuFormatError("give the time column or, for a file without one, the sample rate (rate_hz)")
    wanted: list[str] = (
        [*acc_names, *gyr_names] if rate_hz is not None else [str(time_col), *acc_names, *gyr_names]
    )
    missing = [name for name in wanted if name not in header]
    if missing:
        hint = " (a file without a time column needs its sample rate: rate_hz)" if time_col in missing else ""
        raise ImuFormatError(
            f"line {header_line}: missing column(s) {', '.join(missing)} (header has {', '.join(header)})"
            + hint
        )
    idx = [header.index(name) for name in wanted]
    fast = _fast_body(data, header_line, idx, cancelled)
    if fast is not None:
        values, lines = fast
    else:
        try:
            values, lines = _slow_body(reader, idx, wanted, cancelled)
        except csv.Error as exc:  # e.g. a bare carriage return inside a row
            raise ImuFormatError(f"line {reader.line_num}: not a valid CSV row ({exc})") from None
    if values.shape[0] < min_samples:
        raise ImuFormatError(f"too few samples: {values.shape[0]} data row(s), need at least {min_samples}")
    if rate_hz is not None:
        values = np.column_stack((np.arange(values.shape[0]) / float(rate_hz), values))
        wanted = ["(sample index)", *wanted]
    finite = np.isfinite(values)
    if not finite.all():
        i, j = np.argwhere(~finite)[0]
        raise ImuFormatError(f"line {lines[i]}: column {wanted[j]!r} is not finite ({values[i, j]!r})")
    keep, dropped = _clean_times(values[:, 0], lines, on_bad_time)
    values, lines = values[keep], lines[keep]
    if values.shape[0] < min_samples:
        raise ImuFormatError(
            f"too few samples with increasing time: {values.shape[0]}, need at least {min_samples}"
        )
    t_s = np.ascontiguousarray(values[:, 0])
    return ImuRecording(
        t_s=t_s,
        accel_mps2=np.ascontiguousarray(values[:, 1:4] * acc_scale),
        gyro_radps=np.ascontiguousarray(values[:, 4:7] * gyr_scale),
        lines=lines,
        dropped_lines=dropped,
        gaps=_find_gaps(t_s, lines, gap_factor),
    )


def _fast_body(
    data: str, header_line: int, idx: list[int], cancelled: CancelCheck = None
) -> tuple[np.ndarray, np.ndarray] | None:
    """numpy's C parser for the plain case (no quotes, CR or blank lines, every field a number);
    None sends the caller to the row-by-row parser, which names the first bad line."""
    pos = 0
    for _ in range(header_line):
        pos = data.find("\n", pos) + 1
        if pos == 0:
            return None
    body = data[pos:]
    if not body or "\r" in body or '"' in body or "\n\n" in body or body[0] == "\n":
        return None
    n_rows = body.count("\n") + (0 if body.endswith("\n") else 1)
    parts = []
    start = 0
    while start < len(body):  # whole lines of about CHUNK_BYTES each
        check(cancelled)
        end = body.find("\n", start + CHUNK_BYTES) + 1 or len(body)
        try:
            parts.append(
                np.loadtxt(
                    io.StringIO(body[start:end]),
                    delimiter=",",
                    usecols=idx,
                    ndmin=2,
                    comments=None,
                    dtype=np.float64,
                )
            )
        except ValueError:
            return None
        start = end
    values = np.concatenate(parts) if len(parts) != 1 else parts[0]
    if values.shape != (n_rows, len(idx)):
        return None
    return values, np.arange(header_line + 1, header_line + 1 + n_rows, dtype=np.int64)


def _slow_body(
    reader, idx: list[int], wanted: list[str], cancelled: CancelCheck = None
) -> tuple[np.ndarray, np.ndarray]:
    """Row-by-row parsing with the csv module: blank lines skipped, errors name the line."""
    need = max(idx) + 1
    rows: list[list[str]] = []
    line_nos: list[int] = []
    for row in reader:
        if reader.line_num % CHUNK_ROWS == 0:
            check(cancelled)
        if not row or not any(f.strip() for f in row):
            continue  # blank line
        if len(row) < need:
            raise ImuFormatError(f"line {reader.line_num}: {len(row)} field(s), expected at least {need}")
        rows.append([row[i] for i in idx])
        line_nos.append(reader.line_num)
    if not rows:
        return np.zeros((0, len(idx))), np.zeros(0, dtype=np.int64)
    return _to_float_rows(rows, line_nos, wanted, cancelled), np.asarray(line_nos, dtype=np.int64)


def recording_from_arrays(t_s: np.ndarray, accel_mps2: np.ndarray, gyro_radps: np.ndarray) -> ImuRecording:
    """Wrap in-memory SI arrays (already clean, e.g. a dataset) as an `ImuRecording`."""
    t_s = np.ascontiguousarray(np.asarray(t_s, dtype=np.float64).ravel())
    acc = np.ascontiguousarray(np.asarray(accel_mps2, dtype=np.float64))
    gyr = np.ascontiguousarray(np.asarray(gyro_radps, dtype=np.float64))
    if acc.shape != (t_s.size, 3) or gyr.shape != (t_s.size, 3):
        raise ImuFormatError("accelerometer and gyroscope arrays must be (N, 3) with N timestamps")
    if t_s.size < 2 or np.any(np.diff(t_s) <= 0.0):
        raise ImuFormatError("timestamps must be at least two and strictly increasing")
    if not (np.isfinite(t_s).all() and np.isfinite(acc).all() and np.isfinite(gyr).all()):
        raise ImuFormatError("the arrays contain NaN or infinite values")
    lines = np.arange(2, t_s.size + 2, dtype=np.int64)
    return ImuRecording(t_s, acc, gyr, lines, [], _find_gaps(t_s, lines, GAP_FACTOR))
