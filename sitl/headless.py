"""Run the simulated vehicle without sockets (tests, benchmark, offline comparison)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bimppi_link import schema

from . import config as sim_config
from .physics import Contact, ardupilot_euler
from .pilot import Scenario, ScriptedPilot
from .sim import SimVehicle
from .truthlog import TruthLog


def vehicle_for(scenario: Scenario, base: dict[str, Any] | None = None,
                seed: int = 0) -> SimVehicle:
    data = dict(base or {})
    if scenario.sim:
        data = schema.deep_merge(data, scenario.sim)
    return SimVehicle(sim_config.from_mapping(data), seed, scenario.start.state())


def run_scenario(scenario: Scenario, seed: int = 0, duration_s: float | None = None,
                 base: dict[str, Any] | None = None, truth_log: str | Path | None = None,
                 log: Any = None) -> tuple[SimVehicle, ScriptedPilot]:
    v = vehicle_for(scenario, base, seed)
    pilot = ScriptedPilot(scenario, log)
    pilot.prepare(v)
    end = round((duration_s if duration_s is not None else scenario.duration_s) * 1e6)
    tl = TruthLog(truth_log, v.res.sim.truth_log.rate_hz) if truth_log else None
    try:
        while v.t_us < end:
            pilot.update(v)
            v.tick()
            if tl is not None:
                tl.maybe_write(v)
    finally:
        if tl is not None:
            tl.close()
    return v, pilot


@dataclass(frozen=True)
class Outcome:
    ok: bool
    problems: tuple[str, ...]


def check(scenario: Scenario, v: SimVehicle) -> Outcome:
    e = scenario.expect
    p = v.physics
    ap = v.autopilot
    problems: list[str] = []
    if e.contact is not None and p.contact != Contact[e.contact.upper()]:
        problems.append(f"contact {p.contact.name.lower()}, expected {e.contact}")
    if e.roll_deg is not None:
        roll = math.degrees(ardupilot_euler(p.q)[0])
        err = (roll - e.roll_deg + 180.0) % 360.0 - 180.0
        if abs(err) > e.roll_tolerance_deg:
            problems.append(f"roll {roll:.1f} deg, expected {e.roll_deg} +- "
                            f"{e.roll_tolerance_deg}")
    if e.armed is not None and ap.armed != e.armed:
        problems.append(f"armed {ap.armed}, expected {e.armed}")
    if e.mode is not None and ap.mode != _mode(e.mode):
        problems.append(f"mode {ap.mode}, expected {e.mode}")
    if p.crashes > e.max_crashes:
        problems.append(f"{p.crashes} crashes")
    if p.pipe_strikes > e.max_pipe_strikes:
        problems.append(f"{p.pipe_strikes} pipe strikes")
    if e.captures is not None and p.captures != e.captures:
        problems.append(f"{p.captures} pipe captures, expected {e.captures}")
    return Outcome(not problems, tuple(problems))


def _mode(name: str) -> int:
    from bimppi_link.protocol import CopterMode

    return int(CopterMode[name])
