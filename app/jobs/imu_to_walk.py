"""Job kind ``imu_to_walk`` (internal): turn a walk's raw IMU recording into its steps.

Posted by a ``POST /v1/walks`` with ``format=imu``: the recording was parsed at upload (bad files are
a 422 there); this job runs the ZUPT-aided INS and stride segmentation (paper Sec. 5.1.1,
``app/engine/imu/zupt.py``) and stores the steps, after which the walk is ``ready`` like any other.
``job.inputs`` holds the walk id and the parser's column and unit choices, ``job.params`` the ZUPT
parameters (:class:`app.engine.imu.params.ZuptParams`: the upload's ``imu_params``, the defaults for
the fields not given). The result names the strides the gait-cycle check flagged.
"""

from __future__ import annotations

import json

from sqlalchemy.orm import Session

from app.db.models import Walk
from app.engine import walk as walk_io
from app.engine import walk_files
from app.engine.imu import imu_io, zupt
from app.jobs.base import JobFailed, JobKind, JobSnapshot

#: the parser options an upload may set, stored in the job's inputs
PARSE_OPTIONS = ("time_col", "accel_cols", "gyro_cols", "accel_units", "gyro_units", "rate_hz")


def convert(
    imu_csv: str, options: dict, params: zupt.ZuptParams | None = None, cancelled=None
) -> tuple[zupt.Steps, walk_io.Walk]:
    """Parse the recording with the upload's options and run ZUPT with ``params`` (the defaults when
    None): the steps and the walk they make. ``cancelled`` is asked every chunk of the parse and
    between ZUPT's phases, a fraction of a second each for the largest upload; it raises
    :class:`app.engine.cancel.Cancelled`."""
    parse = {k: options[k] for k in PARSE_OPTIONS if k in options}
    recording = imu_io.parse_imu_csv(imu_csv, **parse, cancelled=cancelled)
    steps, _ = zupt.process_recording(recording, params, cancelled=cancelled)
    return steps, zupt.steps_to_walk(steps)


def _mark_failed(session_factory, walk_id: int) -> None:
    with session_factory() as session:
        row = session.get(Walk, walk_id)
        if row is not None:
            row.status = "failed"
            session.commit()


def handler(session_factory, job: JobSnapshot, report_progress, is_cancelled):
    walk_id = job.inputs["walk_id"]
    with session_factory() as session:
        row = session.get(Walk, walk_id)
        if row is None:
            raise JobFailed(f"walk {walk_id} was deleted before its IMU recording was converted")
        imu_csv = row.imu_csv or ""
    report_progress(0.0, f"ZUPT on the IMU recording of walk {walk_id}")
    try:
        steps, walk = convert(imu_csv, job.inputs, zupt.ZuptParams.from_dict(job.params), is_cancelled)
    except (imu_io.ImuFormatError, walk_io.WalkFormatError) as exc:
        _mark_failed(session_factory, walk_id)
        raise JobFailed(f"walk {walk_id}: the IMU recording gives no usable walk: {exc}") from None

    def write(session: Session) -> dict:
        row = session.get(Walk, walk_id)
        if row is None:
            raise JobFailed(f"walk {walk_id} was deleted while its IMU recording was converted")
        row.n_steps = walk.n_steps
        row.length_m = walk.length_m
        row.walk_json = json.dumps(walk_files.walk_to_json_dict(walk), separators=(",", ":"))
        row.status = "ready"
        return {
            "walk_id": walk_id,
            "n_steps": int(walk.n_steps),
            "length_m": float(walk.length_m),
            "flagged_strides": steps.flag_counts(),
        }

    return write


KIND = JobKind("imu_to_walk", None, None, handler)
