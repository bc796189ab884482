"""FootSLAM parameters: every filter setting with its default, and the checks of JSON-given values."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from app.engine import resampling as rs
from app.engine.transition_map import DEFAULT_ALPHA


@dataclass(frozen=True)
class FootSlamParams:
    """Every filter parameter, with its default. Build from JSON with :meth:`from_dict`.

    Error model defaults were tuned on the office simulator (``app.engine.sim``).
    """

    #: particles of the filter (the paper uses 10 000)
    n_particles: int = 10_000
    #: hexagon radius R, centre to vertex (paper 5.1.1: 0.5 m)
    hex_radius_m: float = 0.5
    #: Dirichlet prior count per edge, alpha_ij of eq. 18 (paper: 0.8)
    alpha: float = DEFAULT_ALPHA
    #: standard deviation of the per-step increment of the heading-offset random walk
    heading_rw_sigma_rad: float = math.radians(0.3)
    #: standard deviation of the initial heading offset (0: the start heading is known)
    initial_heading_sigma_rad: float = 0.0
    #: standard deviation of the start position per axis (0: the start is known; Turbo FeetSLAM
    #: rounds >= 1 start from an estimated pose and let the prior map correct it)
    initial_position_sigma_m: float = 0.0
    #: standard deviation of the stride scale-factor error, drawn once per particle (fraction of a step)
    scale_sigma_frac: float = 0.02
    #: standard deviation of the additive white noise on each step, per axis
    step_noise_sigma_m: float = 0.02
    #: each crossing's eq. 18 factor is divided by this reference probability; 1 gives eq. 18 exactly.
    #: The default 1/6 (the uniform, map-free transition probability) makes the weight a likelihood
    #: ratio against a uniform random walk, which removes the bias of eq. 18 towards particles that
    #: cross fewer edges (shrunk scale, grid-aligned headings); see the module docstring.
    crossing_reference_prob: float = 1.0 / 6.0
    #: resample when the effective sample size falls below this fraction of n_particles. 0.3: fewer
    #: resamplings keep more distinct early histories for the loop closures to choose from
    #: (bench/RESULTS.md, footslam_accuracy.py)
    ess_threshold_frac: float = 0.3
    #: resampling scheme (see app.engine.resampling.SCHEMES)
    resampling: str = "systematic"
    #: the entropy time series is computed every this many steps (and at step 0 and the last step)
    entropy_stride_steps: int = 40
    #: steps at which to keep a snapshot of the accumulated map (0 = before the first step)
    snapshot_steps: tuple[int, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "snapshot_steps", tuple(self.snapshot_steps))
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        _check_int(self, "n_particles", 1, 10_000_000)
        for name, lo, open_lo in (
            ("hex_radius_m", 0.0, True),
            ("alpha", 0.0, True),
            ("heading_rw_sigma_rad", 0.0, False),
            ("initial_heading_sigma_rad", 0.0, False),
            ("initial_position_sigma_m", 0.0, False),
            ("scale_sigma_frac", 0.0, False),
            ("step_noise_sigma_m", 0.0, False),
            ("crossing_reference_prob", 0.0, True),
        ):
            _check_float(self, name, lo, open_lo)
        if self.scale_sigma_frac > 0.5:
            raise ValueError(f"scale_sigma_frac must be at most 0.5, got {self.scale_sigma_frac!r}")
        _check_float(self, "ess_threshold_frac", 0.0, False)
        if self.ess_threshold_frac > 1.0:
            raise ValueError(f"ess_threshold_frac must be between 0 and 1, got {self.ess_threshold_frac!r}")
        if self.resampling not in rs.SCHEMES:
            raise ValueError(f"resampling must be one of {', '.join(rs.SCHEMES)}, got {self.resampling!r}")
        _check_int(self, "entropy_stride_steps", 1, 10**9)
        for s in self.snapshot_steps:
            if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
                raise ValueError(f"snapshot_steps must be non-negative integers, got {s!r}")
        object.__setattr__(self, "snapshot_steps", tuple(sorted({int(s) for s in self.snapshot_steps})))

    @classmethod
    def from_dict(cls, data: Mapping | None) -> FootSlamParams:
        """Parameters from a JSON-like dict; unknown keys or bad values raise ValueError naming the field."""
        data = dict(data or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown FootSLAM parameter {unknown[0]!r}; known: {', '.join(sorted(names))}")
        if "snapshot_steps" in data:
            steps = data["snapshot_steps"]
            if not isinstance(steps, list | tuple):
                raise ValueError(f"snapshot_steps must be a list of step indices, got {steps!r}")
            data["snapshot_steps"] = tuple(steps)
        return cls(**data)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["snapshot_steps"] = list(self.snapshot_steps)
        return d


def _check_int(obj, name: str, lo: int, hi: int) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
        raise ValueError(f"{name} must be an integer between {lo} and {hi}, got {v!r}")
    object.__setattr__(obj, name, int(v))


def _check_float(obj, name: str, lo: float, open_lo: bool) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
        raise ValueError(f"{name} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v) or v < lo or (open_lo and v == lo):
        raise ValueError(f"{name} must be a finite number {'>' if open_lo else '>='} {lo:g}, got {v!r}")
    object.__setattr__(obj, name, v)  # ints from JSON become floats (one numba specialisation)
