"""Cancellation inside the engine's long loops: the alignment searches, the FootSLAM filter and Turbo
FeetSLAM (in one process and with its process pool) ask ``cancelled()`` at least every second of work
and raise ``Cancelled`` at the first True, doing no further work, long before the computation would
have ended. Work is measured as this process's CPU time (all its threads), so that a loaded machine
descheduling the test does not count as work; the search's threads are at most ``THREADS``."""

from __future__ import annotations

import os
import time

import numba
import numpy as np
import pytest

from app.engine import alignment
from app.engine.cancel import Cancelled
from app.engine.footslam import FootSlamParams, run_footslam
from app.engine.sim import simulate_office
from app.engine.transition_map import TransitionMap
from app.engine.turbo import TurboParams, run_turbo
from tests.helpers import random_walk_steps

#: threads doing the work at once: numba's, or scipy.fft's two workers
THREADS = max(2, min(numba.get_num_threads(), os.cpu_count() or 1))
#: the most work (CPU seconds) between two looks at ``cancelled()``: a second on every thread
MAX_GAP_S = 1.0 * THREADS
#: the work done after ``cancelled()`` first answered True: unwinding only, no further step
MAX_AFTER_S = 0.5


class CancelAfter:
    """``cancelled()`` answering True once ``after_s`` of CPU time have passed since its first call;
    records the CPU time of every call."""

    def __init__(self, after_s: float, clock=time.process_time):
        self.after_s, self.clock = after_s, clock
        self.calls: list[float] = []
        self.true_at: float | None = None

    def __call__(self) -> bool:
        now = self.clock()
        self.calls.append(now)
        if now - self.calls[0] < self.after_s:
            return False
        if self.true_at is None:
            self.true_at = now
        return True

    def check_stopped(self, raised_at: float) -> None:
        """It answered True once and was not asked again; the raise came right after; no gap between
        two looks was longer than MAX_GAP_S."""
        assert self.true_at is not None and self.calls[-1] == self.true_at
        assert raised_at - self.true_at < MAX_AFTER_S
        gaps = np.diff(self.calls)
        assert len(gaps) >= 3 and gaps.max() < MAX_GAP_S, gaps.max()


def _run_until_cancelled(fn, cancel: CancelAfter) -> float:
    """Run ``fn()``, which must raise Cancelled; the time on ``cancel``'s clock at which it raised."""
    with pytest.raises(Cancelled):
        fn()
    return cancel.clock()


@pytest.fixture(scope="module")
def walked_map() -> tuple[np.ndarray, TransitionMap]:
    rng = np.random.default_rng(5)
    xy = np.vstack([[0.0, 0.0], np.cumsum(random_walk_steps(rng, 600), axis=0)])
    return xy, TransitionMap.from_path(xy)


def test_align_maps_stops_in_its_rotation_loop(walked_map):
    """3,600 rotations (0.1 deg): about a hundred seconds of search, cancelled after 1 s."""
    _, q = walked_map
    p = q.transformed(-0.5, -1.3, 0.9)
    cancel = CancelAfter(1.0)
    t0 = time.process_time()
    raised = _run_until_cancelled(
        lambda: alignment.align_maps(p, q, rotation_step_deg=0.1, max_shift_m=10.0, cancelled=cancel), cancel
    )
    cancel.check_stopped(raised)
    assert raised - t0 < 1.0 + MAX_GAP_S + MAX_AFTER_S


def test_align_maps_brute_force_stops_between_cells(walked_map):
    _, q = walked_map
    cancel = CancelAfter(0.5)
    raised = _run_until_cancelled(
        lambda: alignment.align_maps(
            q, q, rotation_step_deg=30.0, max_shift_m=10.0, method="brute_force", cancelled=cancel
        ),
        cancel,
    )
    cancel.check_stopped(raised)


def test_align_path_stops(walked_map):
    """The path search (Turbo FeetSLAM's round-0 merge): 1.1-1.5 s of CPU here, cancelled after 0.3 s
    (after 1 s it sometimes finished first)."""
    xy, q = walked_map
    cancel = CancelAfter(0.3)
    raised = _run_until_cancelled(lambda: alignment.align_path(xy, q, cancelled=cancel), cancel)
    cancel.check_stopped(raised)


def test_an_uncancelled_search_gives_the_same_result(walked_map):
    """Asking ``cancelled()`` changes nothing of the result while it answers False."""
    _, q = walked_map
    p = q.transformed(-0.5, -1.3, 0.9)
    asked = []
    a = alignment.align_maps(p, q, rotation_step_deg=10.0, max_shift_m=6.0)
    b = alignment.align_maps(
        p, q, rotation_step_deg=10.0, max_shift_m=6.0, cancelled=lambda: asked.append(1) is None and False
    )
    assert (a.rotation_rad, a.tx_m, a.ty_m, a.score) == (b.rotation_rad, b.tx_m, b.ty_m, b.score)
    assert len(asked) >= 36  # once per rotation at least


@pytest.fixture(scope="module")
def compiled():
    """The filter's numba kernels compiled (the first step of a process compiles them: not work that
    a check between steps could interrupt)."""
    run_footslam(random_walk_steps(np.random.default_rng(1), 20), FootSlamParams(n_particles=20), 0)


def test_run_footslam_stops_between_steps(compiled):
    steps = random_walk_steps(np.random.default_rng(2), 20_000)
    cancel = CancelAfter(0.5)
    seen: list[tuple[float, int]] = []
    params = FootSlamParams(n_particles=500, entropy_stride_steps=50)

    def progress(status):
        seen.append((time.process_time(), status.step))

    raised = _run_until_cancelled(
        lambda: run_footslam(steps, params, 1, progress=progress, cancelled=cancel), cancel
    )
    cancel.check_stopped(raised)
    assert seen[-1][0] < cancel.true_at  # no step after the True answer
    assert 0 < seen[-1][1] < len(steps)


@pytest.mark.parametrize("processes", [1, 2])
def test_run_turbo_stops_inside_a_run(compiled, processes):
    """A round of two long FootSLAM runs, cancelled while they run: in one process the run stops at
    its next step, with the pool the caller is answered within a poll (the pool's runs stop at their
    next step; the caller waits, so its clock is the wall clock there)."""
    walks = [w.walk for w in simulate_office(4000, seed=3, n_walkers=2).walkers]
    params = TurboParams(rounds=1, processes=processes, footslam=FootSlamParams(n_particles=400))
    cancel = CancelAfter(2.0) if processes == 1 else CancelAfter(5.0, time.perf_counter)
    raised = _run_until_cancelled(lambda: run_turbo(walks, params, seed=0, cancelled=cancel), cancel)
    cancel.check_stopped(raised)


@pytest.fixture(scope="module")
def long_imu_csv() -> str:
    """About 10 MB of IMU recording (eight copies of a 40-stride walk, 78,400 samples): seconds to parse and
    convert, looked at every chunk."""
    import io

    from app.engine.sim import imu_signal

    sim = imu_signal.simulate_walk_imu(np.random.default_rng(2), 40)
    period_s = sim.t_s[1] - sim.t_s[0]
    blocks = [
        np.column_stack((sim.t_s + k * (sim.t_s[-1] + period_s), sim.accel_mps2, sim.gyro_radps))
        for k in range(8)
    ]
    buf = io.StringIO()
    np.savetxt(
        buf, np.vstack(blocks), delimiter=",", fmt="%.17g", header="time,a1,a2,a3,w1,w2,w3", comments=""
    )
    return buf.getvalue()


IMU_COLUMNS = {"time_col": "time", "accel_cols": "a1,a2,a3", "gyro_cols": "w1,w2,w3"}


@pytest.mark.parametrize("parser", ["fast", "row by row"])
def test_imu_conversion_looks_every_chunk_and_stops(long_imu_csv, parser):
    """Parsing (numpy's parser, or the csv module's for CRLF files) and ZUPT look at ``cancelled()``
    every chunk (well under a second of work) and stop at the first True."""
    from app.engine.imu import imu_io, zupt

    csv = long_imu_csv if parser == "fast" else long_imu_csv.replace("\n", "\r\n")
    # the parse and ZUPT run in this thread alone: its CPU time, not the process's, which also counts
    # threads an earlier test of this process left (CI once saw a 2.27 s first gap, the others 0.13-0.18)
    never = CancelAfter(float("inf"), time.thread_time)
    rec = imu_io.parse_imu_csv(csv, **IMU_COLUMNS, cancelled=never)
    steps, _ = zupt.process_recording(rec, None, cancelled=never)
    assert rec.n_samples == len(csv.splitlines()) - 1 == 8 * 9800 and len(steps.t_s) > 100
    gaps = np.diff(never.calls)
    assert len(never.calls) >= 8 and gaps.max() < MAX_GAP_S, gaps.max()
    # the same with no cancel check: the same recording
    plain = imu_io.parse_imu_csv(csv, **IMU_COLUMNS)
    np.testing.assert_array_equal(plain.accel_mps2, rec.accel_mps2)
    np.testing.assert_array_equal(plain.t_s, rec.t_s)

    cancel = CancelAfter(0.05, time.thread_time)  # the parse takes 0.2-0.4 s of CPU: stop it well inside
    raised = _run_until_cancelled(lambda: imu_io.parse_imu_csv(csv, **IMU_COLUMNS, cancelled=cancel), cancel)
    assert cancel.true_at is not None and cancel.calls[-1] == cancel.true_at  # not asked again
    assert raised - cancel.true_at < MAX_AFTER_S and len(cancel.calls) < len(never.calls)
