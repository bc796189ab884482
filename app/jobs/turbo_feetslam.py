"""Job kind ``turbo_feetslam``: Turbo FeetSLAM over several walks of one site (paper 5.2.2), its rounds
fanned out over every worker of the queue.

Each FootSLAM run of a round is a child job of kind ``turbo_footslam_run`` (app/jobs/turbo_footslam_run.py)
that any worker on any host may take. The parent stages a round's children and *waits*, holding no
worker; once they have all finished it is claimed again, merges the round (alignment, eq. 35/37) with
:mod:`app.engine.turbo.rounds` and either stages the next round or stores the result. The result is the
one :func:`app.engine.turbo.run_turbo` gives for the same seed.

Outputs: the merged map (common frame) and each walk's last FootSLAM map moved into the common frame,
as maps; the transforms and per-round figures (map entropy eq. 26, step entropy rate eq. 32, relative
map entropy eq. 35/37 to the previous round, in bits) in the result; the walks' best paths in the
common frame as the ``paths`` artifact. Every round but the last is kept as it ends: its merged map
(role ``round-<r>``), the result so far (the rounds, each with its ``map_id``, and the transforms) and
the paths, written with the step that fans out the next round, so a job cancelled or failed in a
later round keeps the rounds it finished. ``params.processes`` is not used by the service (the workers
are the parallelism).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Job, JobStatus, Walk
from app.engine import transition_map as tm
from app.engine import turbo
from app.engine.turbo import rounds
from app.jobs.base import (
    DbId,
    JobFailed,
    JobInterrupted,
    JobKind,
    JobLimits,
    JobSnapshot,
    Prepared,
    check_estimate,
    params_field,
    parse_params,
)
from app.services import maps as map_service
from app.services import queue, scope
from app.services import walks as walk_service
from app.services.artifacts import add_artifact, artifact_data, drop_artifacts, put_artifact
from app.services.errors import InvalidInputError, NotFoundError

#: A child's inputs written by the parent, and its output (app/jobs/turbo_footslam_run.py).
PRIOR_ARTIFACT = "prior"
RUN_ARTIFACT = "run"

MAX_WALKS = 50


class TurboRequest(BaseModel):
    """Run Turbo FeetSLAM on walks ``walk_ids`` (all of one site) with ``params`` (TurboParams)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["turbo_feetslam"]
    walk_ids: list[DbId] = Field(min_length=1, max_length=MAX_WALKS)
    params: params_field(turbo.TurboParams) = Field(  # type: ignore[valid-type]
        default_factory=dict,
        description="the Turbo FeetSLAM parameters, with the FootSLAM parameters under 'footslam' "
        "(app/engine/turbo/model.py)",
    )
    seed: int = Field(0, ge=0, le=2**63 - 1)


def prepare(session: Session, req: TurboRequest, limits: JobLimits) -> Prepared:
    if len(set(req.walk_ids)) != len(req.walk_ids):
        raise InvalidInputError("walk_ids lists a walk more than once", field="walk_ids")
    stmt = scope.restrict(select(Walk).where(Walk.id.in_(req.walk_ids)), Walk.site_id)
    rows = {w.id: w for w in session.scalars(stmt)}
    missing = [i for i in req.walk_ids if i not in rows]
    if missing:
        raise NotFoundError("walk", missing[0], field="walk_ids")
    for i in req.walk_ids:
        walk_service.require_ready(session, rows[i])
    sites = {rows[i].site_id for i in req.walk_ids}
    if len(sites) > 1:
        raise InvalidInputError(
            f"the walks belong to different sites {sorted(sites)}; Turbo FeetSLAM merges walks of one site",
            field="walk_ids",
        )
    params = parse_params(turbo.TurboParams, req.params)
    steps = [rows[i].n_steps for i in req.walk_ids]
    check_estimate(
        turbo.estimate(params, steps),
        limits,
        f"Turbo FeetSLAM on {len(steps)} walks ({sum(steps):,} steps) with "
        f"{params.footslam.n_particles:,} particles, {turbo.runs_per_walk(params)} runs per walk",
    )
    return Prepared(
        site_id=sites.pop(),
        inputs={"walk_ids": list(req.walk_ids), "seed": req.seed},
        params=params.to_dict(),
    )


#: The parent's record between steps: the state after the last merge and the round now running.
STATE_ARTIFACT = "turbo_state"
CHILD_KIND = "turbo_footslam_run"


def transform_doc(t: turbo.Transform | None) -> dict | None:
    return None if t is None else t.as_dict()


def transform_of(doc: dict | None) -> turbo.Transform | None:
    return None if doc is None else turbo.Transform(doc["rotation_rad"], doc["tx_m"], doc["ty_m"])


def outcome_doc(o: turbo.WalkOutcome) -> dict:
    """The JSON form of a walk's outcome (its map, best path, transform; NaN evidence as null)."""
    ev = o.log_evidence_nats
    return {
        "map": tm.to_json_dict(o.map),
        "best_path": np.asarray(o.best_path).tolist(),
        "transform": transform_doc(o.transform),
        "native": o.native,
        "log_evidence_nats": None if ev != ev else ev,
    }


def outcome_of(doc: dict) -> turbo.WalkOutcome:
    ev = doc["log_evidence_nats"]
    return turbo.WalkOutcome(
        tm.from_json_dict(doc["map"]),
        np.asarray(doc["best_path"], np.float64).reshape(-1, 3),
        transform_of(doc["transform"]) or turbo.Transform(),
        bool(doc["native"]),
        float("nan") if ev is None else float(ev),
    )


def state_doc(state: rounds.TurboState) -> dict:
    """The JSON form of a round state; of each round's figures the numbers, transforms and order (the
    per-round paths are not kept, the result has only the last round's)."""
    return {
        "round": state.round,
        "transforms": [transform_doc(t) for t in state.transforms],
        "merged": tm.to_json_dict(state.merged),
        "reference": state.reference,
        "finished": state.finished,
        "frame": transform_doc(state.frame),
        "alternatives": [[transform_doc(t) for t in alts] for alts in state.alternatives],
        "walk_map_entropy_bits": list(state.walk_map_entropy_bits),
        "alternative_heading_sigma_deg": [list(x) for x in state.alternative_heading_sigma_deg],
        "not_merged": list(state.not_merged),
        "best_round": state.best_round,
        "best_outcomes": [outcome_doc(o) for o in state.best_outcomes],
        "best_frame": transform_doc(state.best_frame),
        "figures": [
            {
                "round": f.round,
                "map_entropy_bits": f.map_entropy_bits,
                "step_entropy_rate_bits": f.step_entropy_rate_bits,
                "working_map_entropy_bits": f.working_map_entropy_bits,
                "working_step_entropy_rate_bits": f.working_step_entropy_rate_bits,
                "relative_map_entropy_bits": f.relative_map_entropy_bits,
                "merge_order": list(f.merge_order),
                "transforms": [transform_doc(t) for t in f.transforms],
            }
            for f in state.figures
        ],
    }


def state_of(doc: dict) -> rounds.TurboState:
    # records staged before the working-frame figures were kept: theirs were the working frame's
    figures = [
        turbo.RoundFigures(
            f["round"],
            f["map_entropy_bits"],
            f["step_entropy_rate_bits"],
            f["relative_map_entropy_bits"],
            list(f["merge_order"]),
            [transform_of(t) for t in f["transforms"]],
            [],
            f.get("working_map_entropy_bits", f["map_entropy_bits"]),
            f.get("working_step_entropy_rate_bits", f["step_entropy_rate_bits"]),
        )
        for f in doc["figures"]
    ]
    return rounds.TurboState(
        doc["round"],
        [transform_of(t) for t in doc["transforms"]],
        tm.from_json_dict(doc["merged"]),
        doc["reference"],
        figures,
        doc["finished"],
        transform_of(doc.get("frame")) or turbo.Transform(),  # records staged before these existed
        [[transform_of(t) for t in alts] for alts in doc.get("alternatives", [])],
        list(doc.get("walk_map_entropy_bits", [])),
        [list(x) for x in doc.get("alternative_heading_sigma_deg", [])],
        list(doc.get("not_merged", [])),
        # records staged before the best round was kept: the last round is the result
        doc.get("best_round", doc["round"]),
        [outcome_of(o) for o in doc.get("best_outcomes", [])],
        transform_of(doc.get("best_frame")) or turbo.Transform(),
    )


def _runs_total(n_walks: int, params: turbo.TurboParams) -> int:
    """Progress units of a job: every possible run plus the storing, as run_turbo counts them."""
    return n_walks * (params.rounds + 1) + 1


def _load_round(session: Session, child_ids: list[int]) -> tuple[int, list[rounds.RunResult]]:
    """The round of these children and their results in walk order, or JobFailed naming the first
    child that did not succeed."""
    rows = {j.id: j for j in session.scalars(select(Job).where(Job.id.in_(child_ids)))}
    results = []
    for cid in child_ids:
        child = rows[cid]
        if child.status != JobStatus.SUCCEEDED:
            raise JobFailed(
                f"the FootSLAM run of walk {child.inputs['walk_id']} in round {child.inputs['round']} "
                f"(job {cid}) {child.status}: {child.error or child.message}"
            )
        out = artifact_data(session, cid, RUN_ARTIFACT)
        results.append(
            rounds.RunResult(
                tm.from_json_dict(out["map"]),
                np.asarray(out["best_path"]),
                out.get("log_evidence_nats", 0.0),  # runs stored before it was recorded
                out.get("scale_error_frac", 0.0),
            )
        )
    return rows[child_ids[0]].inputs["round"], results


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    """One step of the parent: fan out round 0, or merge the round whose children have finished and
    fan out the next one (or store the result)."""
    params = turbo.TurboParams.from_dict(job.params)
    walk_ids = list(job.inputs["walk_ids"])
    n, seed = len(walk_ids), job.inputs.get("seed", 0)
    total = _runs_total(n, params)
    with session_factory() as session:
        record = artifact_data(session, job.id, STATE_ARTIFACT)
        max_attempts = session.get(Job, job.id).max_attempts
        if record is not None:
            state = None if record["state"] is None else state_of(record["state"])
            r, results = _load_round(session, record["children"])
    if record is None:
        return _fan_out(job, walk_ids, rounds.round_runs(n, params, seed, None), None, max_attempts, total)
    report_progress(n * (r + 1) / total, f"round {r}: aligning and merging {n} maps")
    state, outcomes = rounds.merge(params, state, results, is_cancelled)  # Cancelled: the worker's
    if is_cancelled():
        raise JobInterrupted()
    consumed = list(record["children"])
    so_far = rounds.result(state, outcomes)
    if not state.finished:
        next_runs = rounds.round_runs(n, params, seed, state, outcomes)
        return _fan_out(job, walk_ids, next_runs, state, max_attempts, total, consumed, so_far)
    report_progress(0.99, "storing the maps")
    return _result_writer(job, walk_ids, so_far, consumed)


def _round_map_ids(session: Session, job_id: int) -> list[int | None]:
    """The map of each round the job has stored so far, from its result (empty before round 0 ends)."""
    res = session.scalar(select(Job.result).where(Job.id == job_id)) or {}
    return [x.get("map_id") for x in res.get("rounds", [])]


def _paths_doc(walk_ids, res: turbo.TurboResult) -> dict:
    """The ``paths`` artifact: each walk's best path in the common frame."""
    return {
        str(wid): {"x_m": p[:, 0].tolist(), "y_m": p[:, 1].tolist(), "heading_rad": p[:, 2].tolist()}
        for wid, p in zip(walk_ids, (o.path_common() for o in res.walks), strict=True)
    }


def _result_doc(walk_ids, res: turbo.TurboResult, round_map_ids: list[int | None], maps: dict) -> dict:
    """The job's result: its maps, the reference walk, the transforms, each walk's figures
    (:class:`app.engine.turbo.WalkFigures`) and each round's figures with the map that round merged
    (``round_map_ids``, the last rounds' ones; None for a round not kept). A round's ``map_entropy``
    and ``step_entropy_rate`` are of that stored map (eq. 26, 32); its ``working_*`` ones and
    ``relative_map_entropy`` (eq. 35/37, to the previous round) of its merge in the working frame."""
    round_map_ids = [None] * (len(res.rounds) - len(round_map_ids)) + round_map_ids[-len(res.rounds) :]
    return {
        "maps": maps,
        "reference_walk_id": walk_ids[res.reference_walk],
        "transforms": {str(w): o.transform.as_dict() for w, o in zip(walk_ids, res.walks, strict=True)},
        "walks": [{"walk_id": w, **f.as_dict()} for w, f in zip(walk_ids, res.walk_figures(), strict=True)],
        "rounds": [
            {
                "round": f.round,
                "map_entropy": f.map_entropy_bits,
                "step_entropy_rate": f.step_entropy_rate_bits,
                "relative_map_entropy": f.relative_map_entropy_bits,
                "working_map_entropy_bits": f.working_map_entropy_bits,
                "working_step_entropy_rate_bits": f.working_step_entropy_rate_bits,
                "merge_order_walk_ids": [walk_ids[i] for i in f.merge_order],
                "map_id": map_id,
            }
            for f, map_id in zip(res.rounds, round_map_ids, strict=True)
        ],
        "result_round": res.result_round,
        "result_reason": res.result_reason,
        "units": "bits",
    }


def _fan_out(job, walk_ids, runs, state, max_attempts, total, consumed=(), so_far=None):
    """A writer staging one child job per run (with its prior) and the parent's record: a Wait. With
    ``so_far`` (the rounds merged up to now) it also stores the last round's merged map, the paths and
    the result so far, which the job keeps if it is cancelled or fails later."""
    r = runs[0].round
    n = len(walk_ids)

    def keep_round(session: Session) -> dict:
        row = map_service.add_map(
            session,
            so_far.last_round_map if so_far.last_round_map is not None else so_far.merged_map,
            site_id=job.site_id,
            name=f"Turbo FeetSLAM job {job.id}, round {r - 1} (merged)",
            origin="job",
            job_id=job.id,
            role=f"round-{r - 1}",
        )
        put_artifact(session, job.id, "paths", _paths_doc(walk_ids, so_far))
        ids = [*_round_map_ids(session, job.id), row.id]
        # the result so far is the round of lowest merged map entropy, stored as it ended
        best = ids[so_far.result_round] if 0 <= so_far.result_round < len(ids) else row.id
        return _result_doc(walk_ids, so_far, ids, {"merged": best or row.id})

    def write(session: Session) -> queue.Wait:
        result = keep_round(session) if so_far is not None else None
        ids = []
        for x in runs:
            child = queue.enqueue(
                session,
                CHILD_KIND,
                site_id=job.site_id,
                inputs={
                    "parent_id": job.id,
                    "round": x.round,
                    "walk_index": x.index,
                    "walk_id": walk_ids[x.index],
                    "seed": x.seed,
                    "start": transform_doc(x.start),
                    "spread_start": x.spread_start,
                    "candidate": x.candidate,
                    "repeat": x.repeat,
                    "heading_sigma_rad": x.heading_sigma_rad,
                    "progress_share": n / (len(runs) * total),  # a round is n shares, candidates or not
                },
                params=job.params,
                max_attempts=max_attempts,
                parent_id=job.id,
            )
            ids.append(child.id)
            if x.prior is not None:
                add_artifact(session, child.id, PRIOR_ARTIFACT, tm.to_json_dict(x.prior))
        if consumed:
            drop_artifacts(session, list(consumed), PRIOR_ARTIFACT)
        record = {"state": None if state is None else state_doc(state), "children": ids}
        put_artifact(session, job.id, STATE_ARTIFACT, record)
        return queue.Wait(
            n * r / total,
            f"round {r}: {len(ids)} FootSLAM runs in child jobs {ids[0]}-{ids[-1]}, 0/{len(ids)} done",
            result,
        )

    return write


def _result_writer(job, walk_ids, res: turbo.TurboResult, consumed):
    walk_maps = [o.map_common() for o in res.walks]

    def write(session: Session) -> dict:
        drop_artifacts(session, list(consumed), PRIOR_ARTIFACT)

        def add(tmap, name: str, role: str):
            return map_service.add_map(
                session, tmap, site_id=job.site_id, name=name, origin="job", job_id=job.id, role=role
            )

        merged = add(res.merged_map, f"Turbo FeetSLAM job {job.id} (merged)", "merged")
        per_walk = {}
        for wid, tmap in zip(walk_ids, walk_maps, strict=True):
            per_walk[str(wid)] = add(tmap, f"walk {wid} in the common frame", f"walk {wid}").id
        put_artifact(session, job.id, "paths", _paths_doc(walk_ids, res))
        last_id = merged.id
        if res.result_round != res.rounds[-1].round and res.last_round_map is not None:
            # the result is an earlier round's (it had the lowest merged map entropy): the last
            # round's own map is kept under its round's role
            last = res.rounds[-1].round
            last_id = add(
                res.last_round_map, f"Turbo FeetSLAM job {job.id}, round {last} (merged)", f"round-{last}"
            ).id
        round_maps = [*_round_map_ids(session, job.id), last_id]
        return _result_doc(walk_ids, res, round_maps, {"merged": merged.id, "walks": per_walk})

    return write


KIND = JobKind("turbo_feetslam", TurboRequest, prepare, handler)
