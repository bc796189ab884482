"""Internal job kind ``turbo_footslam_run``: one FootSLAM run of a Turbo FeetSLAM round, a child job of a
``turbo_feetslam`` job (app/jobs/turbo_feetslam.py) that any worker may take.

Inputs (written by the parent): the walk, its index and round, the run's seed, its start pose in the
common frame (rounds >= 1) and, as the ``prior`` artifact, the other walks' map (eq. 18). Output: the
``run`` artifact with the accumulated map (eq. 9), the best path and the log marginal
likelihood (which picks among a walk's round-1 candidates), written with the job's success,
so exactly once whatever happens to the workers (the lease fence of app/services/queue.py).
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.engine import transition_map as tm
from app.engine import turbo
from app.engine.turbo import rounds
from app.jobs.base import JobKind, JobSnapshot
from app.jobs.turbo_feetslam import CHILD_KIND, PRIOR_ARTIFACT, RUN_ARTIFACT, transform_of
from app.services import queue
from app.services import walks as walk_service
from app.services.artifacts import add_artifact, artifact_data


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    params = turbo.TurboParams.from_dict(job.params)
    inputs = job.inputs
    with session_factory() as session:
        walk = walk_service.load_walk(session, inputs["walk_id"])
        prior = artifact_data(session, job.id, PRIOR_ARTIFACT)
    run = rounds.Run(
        inputs["round"],
        inputs["walk_index"],
        inputs["seed"],
        transform_of(inputs["start"]),
        None if prior is None else tm.from_json_dict(prior),
        inputs["spread_start"],
        inputs.get("candidate", 0),
        inputs.get("repeat", 0),
        inputs.get("heading_sigma_rad"),
    )
    label = f"round {run.round}, walk {inputs['walk_id']}"

    def progress(status) -> None:
        report_progress(0.98 * status.step / status.n_steps, f"{label}: step {status.step}/{status.n_steps}")

    res = rounds.run(walk, run, params, progress, cancelled=is_cancelled)  # Cancelled: the worker's

    def write(session: Session) -> dict:
        add_artifact(
            session,
            job.id,
            RUN_ARTIFACT,
            {
                "map": tm.to_json_dict(res.map),
                "best_path": res.best_path.tolist(),
                "log_evidence_nats": res.log_evidence_nats,
                "scale_error_frac": res.scale_error_frac,
            },
        )
        queue.advance_parent(session, job.parent_id, inputs["progress_share"], f"{label}: FootSLAM done")
        return {
            "round": run.round,
            "walk_id": inputs["walk_id"],
            "hexes": res.map.n_hexes,
            "steps_done": int(len(res.best_path) - 1),
        }

    return write


KIND = JobKind(CHILD_KIND, None, None, handler)
