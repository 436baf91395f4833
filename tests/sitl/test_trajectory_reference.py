"""The SITL's physics, estimator and emulated autopilot give the same trajectory as the
stored reference (computed before the simulator's hot loops were optimised): speed-ups may
reorder nothing that changes a result beyond float round-off.

Regenerate only for an intended change of behaviour:

    python tests/sitl/test_trajectory_reference.py --write
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from sitl_helpers import inspect_with_the_pipeline

from sitl import config as sim_config
from sitl.headless import vehicle_for
from sitl.pilot import ScriptedPilot, load
from sitl.sim import SimVehicle

REFERENCE = Path(__file__).with_name("data") / "trajectory_reference.json"
SAMPLE_EVERY = 25  # ticks (50 ms at 500 Hz)
SCENARIOS = {"floor-to-pipe": 14.0, "pipe-to-floor": 8.0, "top-bottom-end": 6.0,
             "bottom-top-start": 6.0}
REL_TOL = 1e-9
ABS_TOL = 1e-9


def _row(v: SimVehicle) -> list[float]:
    p, e = v.physics, v.estimate
    return [p.t_us, int(p.contact), p.px, p.py, p.pz, p.vx, p.vy, p.vz, *p.q, p.wx, p.wy,
            p.wz, p.phi, p.phi_dot, p.normal_force, *p.forces, *v.autopilot.outputs,
            e.roll, e.pitch, e.yaw, e.rollspeed, *e.position]


def scripted(name: str, seconds: float) -> list[list[float]]:
    scenario = load(name)
    v = vehicle_for(scenario, seed=3)
    pilot = ScriptedPilot(scenario, None)
    pilot.prepare(v)
    rows = []
    for i in range(round(seconds * 1e6 / v.tick_us)):
        pilot.update(v)
        v.tick()
        if i % SAMPLE_EVERY == 0:
            rows.append(_row(v))
    return rows


def inspection(seconds: float) -> list[list[float]]:
    """On the pipe in INSPECT, the companion's own pipeline (tuned configuration) sending
    frames at 250 Hz toward a slow turn; the stream stops for 0.3 s in the middle, so HOLD
    and the resume are covered."""
    v = SimVehicle(sim_config.load(), 5)
    rows: list[list[float]] = []
    for i in inspect_with_the_pipeline(v, seconds, 10.0, 0.5):
        if i % SAMPLE_EVERY == 0:
            rows.append(_row(v))
    return rows


def trajectories() -> dict[str, list[list[float]]]:
    out = {name: scripted(name, s) for name, s in SCENARIOS.items()}
    out["inspect-hold-resume"] = inspection(6.0)
    return out


def test_trajectories_match_the_stored_reference() -> None:
    reference = json.loads(REFERENCE.read_text())
    now = trajectories()
    assert set(now) == set(reference)
    for name, rows in reference.items():
        assert len(now[name]) == len(rows), name
        for i, (got, want) in enumerate(zip(now[name], rows, strict=True)):
            assert got == pytest.approx(want, rel=REL_TOL, abs=ABS_TOL), \
                f"{name}: sample {i} (t = {want[0] / 1e6:.3f} s) differs"


def test_the_reference_covers_every_contact_state_and_hold() -> None:
    """Guard against a reference that would pass vacuously (all in one state)."""
    reference = json.loads(REFERENCE.read_text())
    contacts = {row[1] for rows in reference.values() for row in rows}
    assert contacts == {0, 1, 2}
    outputs = {tuple(row[22:26]) for row in reference["inspect-hold-resume"]}
    assert len(outputs) > 20


if __name__ == "__main__" and "--write" in sys.argv:
    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps(trajectories()))
    print(f"wrote {REFERENCE}")
