"""Turbo FeetSLAM in one call: the rounds of :mod:`app.engine.turbo.rounds` one after another, the
FootSLAM runs of a round in a pool of spawned processes."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

import numba

from app.engine.turbo import rounds
from app.engine.turbo.model import Cancelled, TurboParams, TurboResult, WalkOutcome
from app.engine.walk import Walk


def run_turbo(
    walks: Sequence[Walk],
    params: TurboParams | None = None,
    seed: int = 0,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    on_run: Callable[[rounds.Run, rounds.RunResult], None] | None = None,
) -> TurboResult:
    """Run Turbo FeetSLAM on several walks of one building (paper 5.2.2, see :mod:`app.engine.turbo`).

    The rounds are the steps of :mod:`app.engine.turbo.rounds` (which the service fans out as child
    jobs), run here with the FootSLAM runs of a round in parallel processes. Deterministic for a
    seed: every run has its own seed from ``SeedSequence(seed)``. ``progress(fraction, message)`` is
    called after every run, and ``on_run(run, result)`` with the run's own figures (ESS,
    resamplings, scale correction); ``cancelled()`` is checked between runs and raises :class:`Cancelled`.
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

    def check():
        if cancelled is not None and cancelled():
            raise Cancelled()

    def run_round(runs) -> list:
        nonlocal done
        tasks = [(walks[x.index], x, params) for x in runs]
        results = []
        if params.processes > 1 and n > 1:
            # spawn, not fork: forking a process whose numba/OpenMP runtime is live is unsafe
            ctx = multiprocessing.get_context("spawn")
            workers = min(params.processes, n)
            with ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_share_cores, initargs=(workers,)
            ) as pool:
                futures = [pool.submit(_run_task, t) for t in tasks]
                try:
                    for x, f in zip(runs, futures, strict=True):
                        results.append(f.result())
                        if on_run is not None:
                            on_run(x, results[-1])
                        done += n / len(runs)
                        report(f"round {runs[0].round}: FootSLAM {len(results)}/{len(runs)}")
                        check()
                finally:
                    for f in futures:
                        f.cancel()
        else:
            for t in tasks:
                results.append(_run_task(t))
                if on_run is not None:
                    on_run(t[1], results[-1])
                done += n / len(runs)
                report(f"round {runs[0].round}: FootSLAM {len(results)}/{len(runs)}")
                check()
        return results

    def next_round(state, outcomes) -> tuple[rounds.TurboState, list[WalkOutcome]]:
        check()
        return rounds.merge(params, state, run_round(rounds.round_runs(n, params, seed, state, outcomes)))

    state, outcomes = next_round(None, None)
    while not state.finished:
        state, outcomes = next_round(state, outcomes)
    done = total
    report("done")
    return rounds.result(state, outcomes)


def _share_cores(workers: int) -> None:
    """Give each pool process its share of the cores for numba's threads: oversubscribed, OpenMP
    threads that spin between parallel regions take the CPU from the other processes."""
    # numba.config sets its attributes at import time, so its stub has none
    available = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    numba.set_num_threads(max(1, min(available, (os.cpu_count() or 1) // workers)))


def _run_task(args: tuple[Walk, rounds.Run, TurboParams]) -> rounds.RunResult:
    """One run of a round in a pool process (a module-level function: spawned processes import it)."""
    walk, run_, params = args
    return rounds.run(walk, run_, params)
