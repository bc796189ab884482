"""Turbo FeetSLAM in one call: the rounds of :mod:`app.engine.turbo.rounds` one after another, the
FootSLAM runs of a round in a pool of spawned processes."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

import numba

from app.engine.cancel import CancelCheck, Cancelled, check
from app.engine.turbo import rounds
from app.engine.turbo.model import TurboParams, TurboResult, WalkOutcome
from app.engine.walk import Walk

#: how often the parent looks at ``cancelled()`` while the pool runs a round
POLL_S = 0.1
#: set in each pool process by :func:`_init_pool`: the round's stop flag (a multiprocessing Event)
_stop_flag: Any = None


def run_turbo(
    walks: Sequence[Walk],
    params: TurboParams | None = None,
    seed: int = 0,
    progress: Callable[[float, str], None] | None = None,
    cancelled: CancelCheck = None,
    on_run: Callable[[rounds.Run, rounds.RunResult], None] | None = None,
) -> TurboResult:
    """Run Turbo FeetSLAM on several walks of one building (paper 5.2.2, see :mod:`app.engine.turbo`).

    The rounds are the steps of :mod:`app.engine.turbo.rounds` (which the service fans out as child
    jobs), run here with the FootSLAM runs of a round in parallel processes. Deterministic for a
    seed: every run has its own seed from ``SeedSequence(seed)``. ``progress(fraction, message)`` is
    called after every run, and ``on_run(run, result)`` with the run's own figures (ESS,
    resamplings, scale correction); ``cancelled()`` is checked between the filter steps of every run,
    in the merges' alignments and, while a pool runs a round, every :data:`POLL_S` (the pool's runs
    are then stopped at their next step); it raises :class:`app.engine.cancel.Cancelled`.
    """
    params = params or TurboParams()
    if len(walks) < 1:
        raise ValueError("Turbo FeetSLAM needs at least one walk")
    n = len(walks)
    total = n * (params.rounds + 1) + 1
    done = 0.0

    def report(msg):
        if progress is not None:
            progress(min(done / total, 1.0), msg)

    def finished_one(runs, results, run_) -> None:
        nonlocal done
        if on_run is not None:
            on_run(run_, results[-1])
        done += n / len(runs)
        report(f"round {runs[0].round}: FootSLAM {len(results)}/{len(runs)}")

    def run_round(runs) -> list:
        tasks = [(walks[x.index], x, params) for x in runs]
        results: list = []
        if params.processes > 1 and n > 1:
            # spawn, not fork: forking a process whose numba/OpenMP runtime is live is unsafe
            ctx = multiprocessing.get_context("spawn")
            workers = min(params.processes, n)
            stop = ctx.Event()
            pool = ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_init_pool, initargs=(workers, stop)
            )
            stopping = False
            try:
                futures = [pool.submit(_run_task, t) for t in tasks]
                for x, f in zip(runs, futures, strict=True):
                    while not wait([f], timeout=POLL_S, return_when=FIRST_COMPLETED).done:
                        check(cancelled)
                    results.append(f.result())
                    finished_one(runs, results, x)
                    check(cancelled)
            except BaseException:
                # the running tasks stop at their next filter step, the queued ones never start: the
                # pool's processes end by themselves, without holding up the caller
                stopping = True
                stop.set()
                raise
            finally:
                pool.shutdown(wait=not stopping, cancel_futures=stopping)
        else:
            for walk, run_, p in tasks:
                results.append(rounds.run(walk, run_, p, cancelled=cancelled))
                finished_one(runs, results, run_)
        return results

    def next_round(state, outcomes) -> tuple[rounds.TurboState, list[WalkOutcome]]:
        check(cancelled)
        runs = run_round(rounds.round_runs(n, params, seed, state, outcomes))
        return rounds.merge(params, state, runs, cancelled)

    state, outcomes = next_round(None, None)
    while not state.finished:
        state, outcomes = next_round(state, outcomes)
    done = total
    report("done")
    return rounds.result(state, outcomes)


def _init_pool(workers: int, stop) -> None:
    """A pool process: keep the round's stop flag, and take its share of the cores for numba's
    threads (oversubscribed, OpenMP threads that spin between parallel regions take the CPU from the
    other processes)."""
    global _stop_flag
    _stop_flag = stop
    # numba.config sets its attributes at import time, so its stub has none
    available = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    numba.set_num_threads(max(1, min(available, (os.cpu_count() or 1) // workers)))


def _stopped() -> bool:
    return _stop_flag is not None and _stop_flag.is_set()


def _run_task(args: tuple[Walk, rounds.Run, TurboParams]) -> rounds.RunResult | None:
    """One run of a round in a pool process (a module-level function: spawned processes import it);
    None when the round was stopped."""
    walk, run_, params = args
    try:
        return rounds.run(walk, run_, params, cancelled=_stopped)
    except Cancelled:
        return None
