"""Simulators for tests and benchmarks: the office building (:mod:`.floorplan`), walkers' routes
(:mod:`.routes`) and walkers with INS errors (:mod:`.office`), and a foot-mounted IMU's signals
(:mod:`.imu_signal`)."""

from app.engine.sim.floorplan import SYMMETRIC_LAYOUT, FloorPlan, OfficeLayout, office_floor
from app.engine.sim.office import (
    InsErrorModel,
    SimulatedWalker,
    SimulationResult,
    Truth,
    simulate_office,
)

__all__ = [
    "SYMMETRIC_LAYOUT",
    "FloorPlan",
    "InsErrorModel",
    "OfficeLayout",
    "SimulatedWalker",
    "SimulationResult",
    "Truth",
    "office_floor",
    "simulate_office",
]
