"""Plain functions the tests share (fixtures are in tests/conftest.py): random walks and their CSV files,
walk uploads through the API, and access keys made the way `feetslam keys` does."""

from __future__ import annotations

import numpy as np


def random_walk_steps(rng: np.random.Generator, n_steps: int, step_m: float = 0.7) -> np.ndarray:
    """(n, 2) step displacements of a random walk with smoothly turning heading."""
    heading_rad = np.cumsum(rng.normal(0.0, 0.3, n_steps))
    return step_m * np.stack([np.cos(heading_rad), np.sin(heading_rad)], axis=1)


def steps_csv(steps_m: np.ndarray) -> str:
    """The walk CSV file (the dx_m,dy_m form) of step displacements in metres."""
    return "dx_m,dy_m\n" + "".join(f"{dx!r},{dy!r}\n" for dx, dy in steps_m.tolist())


def upload_walks(client, site_id: int, walks) -> list[int]:
    """Upload walks (``app.engine.walk.Walk``) to a site as walk CSV files; their ids, in order."""
    from app.engine.walk_files import walk_to_csv

    ids = []
    for i, w in enumerate(walks):
        r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": (f"w{i}.csv", walk_to_csv(w))})
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    return ids


def make_key(session_factory, site_id: int | None, role: str) -> str:
    """A new access key of ``site_id`` (None: global) and ``role``, made the way `feetslam keys` does."""
    from app.services import keys, scope

    with scope.internal(), session_factory() as session:
        return keys.create_key(session, site_id, role, f"test {role}")[1]
