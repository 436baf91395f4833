"""The SITL vehicle reproduces, bit for bit, every tick of a stored set of runs.

`tests/sitl/data/trajectory_fingerprint.json` was written by this file (`--write`) from the
simulator as it was before its per-tick path was optimised for speed (issue 16). Each run
feeds the exact bits (IEEE 754 doubles) of the true state, the estimate and the autopilot's
outputs after every tick into a SHA-256; the file holds the running digest every
CHECKPOINT_TICKS ticks, so a failure names the first half second that differs. A speed-up
must keep every digest: it may reorder nothing that changes a single bit (unlike
test_trajectory_reference.py, which allows round-off).

The runs: hovering in GUIDED with a target step (the benchmark's case), the pilot's modes
in the air with the sticks off centre (STABILIZE, ALT_HOLD, LOITER), REVERSE flights off
the pipe's underside onto the floor and from the floor up to the pipe, take-off from the
pipe and LAND on the floor, floor to pipe top, and INSPECT on the pipe with the companion's
own pipeline streaming frames (a gap in the middle: HOLD and the resume); several seeds, so
the estimator's noise and the disturbance are on.

Regenerate only for an intended change of behaviour, and say why in the commit:

    python tests/sitl/test_trajectory_fingerprint.py --write
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from sitl_helpers import inspect_with_the_pipeline

from bimppi_link.protocol import (
    RC_CHANNEL_PITCH,
    RC_CHANNEL_ROLL,
    RC_CHANNEL_THROTTLE,
    RC_CHANNEL_YAW,
    CopterMode,
    EchoState,
)
from sitl import config as sim_config
from sitl.autopilot import ARMING_DELAY_US
from sitl.headless import vehicle_for
from sitl.pilot import ScriptedPilot, load
from sitl.sim import SimVehicle, StartState

GOLDEN = Path(__file__).with_name("data") / "trajectory_fingerprint.json"
CHECKPOINT_TICKS = 250  # 0.5 s at 500 Hz


def state_values(v: SimVehicle) -> list[float]:
    """Everything a tick decides that the next ones or the MAVLink shell can see."""
    p, e, ap = v.physics, v.estimate, v.autopilot
    target = ap.target or (math.nan, math.nan, math.nan)
    return [p.t_us, int(p.contact), p.px, p.py, p.pz, p.vx, p.vy, p.vz, *p.q, p.wx, p.wy,
            p.wz, p.phi, p.phi_dot, p.normal_force, p.roll_unwrapped, p.last_disturbance,
            *p.forces, *p.spin, p.reversals, p.captures, p.releases, p.crashes,
            p.touchdowns, p.pipe_strikes,
            e.t_us, *e.q, *e.rates, *e.position, *e.velocity, e.roll, e.pitch, e.yaw,
            e.rollspeed, e.pitchspeed, e.yawspeed,
            *ap.outputs, ap.collective, ap.mode, ap.armed, ap.land_complete, ap.yaw_target,
            ap.alt_target, *target]


class Recorder:
    """The running digest, its checkpoints, and what the run went through (coverage)."""

    def __init__(self) -> None:
        self._hash = hashlib.sha256()
        self.ticks = 0
        self.checkpoints: list[str] = []
        self.contacts: set[int] = set()
        self.modes: set[int] = set()
        self.holds = 0

    def record(self, v: SimVehicle) -> None:
        values = state_values(v)
        self._hash.update(struct.pack(f"<{len(values)}d", *values))
        self.ticks += 1
        self.contacts.add(int(v.physics.contact))
        self.modes.add(v.autopilot.mode)
        if v.autopilot.stream.state == EchoState.HOLD:
            self.holds += 1
        if self.ticks % CHECKPOINT_TICKS == 0:
            self.checkpoints.append(self._hash.hexdigest()[:16])

    def result(self, v: SimVehicle) -> dict:
        return {"checkpoints": self.checkpoints, "final": self._hash.hexdigest(),
                "contacts": sorted(self.contacts), "modes": sorted(self.modes),
                "holds": self.holds, "reversals": v.physics.reversals}


def _ticks(v: SimVehicle, seconds: float) -> Iterator[int]:
    return iter(range(round(seconds * 1e6 / v.tick_us)))


def hover(seed: int, seconds: float = 3.0) -> dict:
    """bench_sitl's headless case, and a target step at 1 s (speed and tilt bounds)."""
    v = SimVehicle(sim_config.load(), seed, StartState("air", position=(0.0, -2.0, 2.0)))
    ap = v.autopilot
    ap.set_mode(int(CopterMode.GUIDED), v.t_us)
    ap.arm(True, v.t_us, force=True)
    ap.armed_at_us -= ARMING_DELAY_US
    ap.set_guided_target((0.0, -2.0, 2.0))
    v.spin_up()
    rec = Recorder()
    for i in _ticks(v, seconds):
        if i == 500:
            ap.set_guided_target((1.5, -1.0, 2.6), 0.4)
        v.tick()
        rec.record(v)
    return rec.result(v)


def sticks(seed: int) -> dict:
    """The pilot's modes in the air, sticks off centre: STABILIZE, ALT_HOLD (climbing),
    LOITER (flying forward and left), each for 1.5 s."""
    v = SimVehicle(sim_config.load(), seed, StartState("air", position=(0.0, -2.0, 2.0)))
    ap = v.autopilot
    ap.arm(True, v.t_us, force=True)
    ap.armed_at_us -= ARMING_DELAY_US
    ap.set_rc({RC_CHANNEL_THROTTLE: 1500})
    v.spin_up()
    plan = {0: (CopterMode.STABILIZE, {RC_CHANNEL_ROLL: 1560, RC_CHANNEL_PITCH: 1470,
                                       RC_CHANNEL_YAW: 1580}),
            750: (CopterMode.ALT_HOLD, {RC_CHANNEL_THROTTLE: 1800, RC_CHANNEL_ROLL: 1450}),
            1500: (CopterMode.LOITER, {RC_CHANNEL_THROTTLE: 1300, RC_CHANNEL_PITCH: 1400,
                                       RC_CHANNEL_ROLL: 1620, RC_CHANNEL_YAW: 1450})}
    rec = Recorder()
    for i in _ticks(v, 4.5):
        if i in plan:
            mode, rc = plan[i]
            ap.set_mode(int(mode), v.t_us)
            ap.set_rc(rc)
        v.tick()
        rec.record(v)
    return rec.result(v)


def scripted(name: str, seed: int, seconds: float) -> dict:
    scenario = load(name)
    v = vehicle_for(scenario, seed=seed)
    pilot = ScriptedPilot(scenario, None)
    pilot.prepare(v)
    rec = Recorder()
    for _ in _ticks(v, seconds):
        pilot.update(v)
        v.tick()
        rec.record(v)
    return rec.result(v)


def inspection(seed: int, seconds: float = 4.0) -> dict:
    """On the pipe in INSPECT, the companion's pipeline (tuned) streaming at 250 Hz toward a
    swinging reference; the stream stops for 0.3 s at 40 % of the run (HOLD, resume)."""
    v = SimVehicle(sim_config.load(), seed)
    rec = Recorder()
    for _ in inspect_with_the_pipeline(v, seconds, 25.0, 0.8):
        rec.record(v)
    return rec.result(v)


RUNS: dict[str, Callable[[], dict]] = {
    **{f"hover-guided/seed{s}": (lambda s=s: hover(s)) for s in (0, 1, 2)},
    **{f"top-bottom-end/seed{s}": (lambda s=s: scripted("top-bottom-end", s, 5.0))
       for s in (1, 2)},
    **{f"pilot-modes/seed{s}": (lambda s=s: sticks(s)) for s in (3, 4)},
    "bottom-top-start/seed1": lambda: scripted("bottom-top-start", 1, 6.0),
    "pipe-to-floor/seed1": lambda: scripted("pipe-to-floor", 1, 15.0),
    "floor-to-pipe/seed2": lambda: scripted("floor-to-pipe", 2, 13.0),
    **{f"inspect-hold-resume/seed{s}": (lambda s=s: inspection(s)) for s in (5, 6)},
}


def _golden() -> dict[str, dict]:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("name", sorted(RUNS))
def test_every_tick_is_bit_identical_to_the_golden_run(name: str) -> None:
    want = _golden()[name]
    got = RUNS[name]()
    for i, (a, b) in enumerate(zip(got["checkpoints"], want["checkpoints"], strict=True)):
        assert a == b, f"{name}: first differs in ticks {i * CHECKPOINT_TICKS}.." \
                       f"{(i + 1) * CHECKPOINT_TICKS} (t {i * 0.5:.1f}..{(i + 1) * 0.5:.1f} s)"
    assert got == want


def test_the_golden_runs_cover_what_they_claim() -> None:
    """Guard against a fingerprint that passes vacuously: every contact state, the flight
    modes, REVERSE, INSPECT with a HOLD and motor reversals, and seeds that differ."""
    golden = _golden()
    assert set(golden) == set(RUNS)
    assert {c for g in golden.values() for c in g["contacts"]} == {0, 1, 2}
    modes = {m for g in golden.values() for m in g["modes"]}
    assert {int(m) for m in CopterMode} == modes
    assert all(golden[f"inspect-hold-resume/seed{s}"]["holds"] > 0 for s in (5, 6))
    assert sum(g["reversals"] for g in golden.values()) > 0
    finals = [g["final"] for g in golden.values()]
    assert len(set(finals)) == len(finals)


def test_one_changed_bit_changes_the_digest() -> None:
    v = SimVehicle(sim_config.load(), 0)
    a, b = Recorder(), Recorder()
    a.record(v)
    v.physics.px = math.nextafter(v.physics.px, 1.0)
    b.record(v)
    assert a.result(v)["final"] != b.result(v)["final"]


if __name__ == "__main__" and "--write" in sys.argv:
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps({name: run() for name, run in RUNS.items()}, indent=1) + "\n")
    print(f"wrote {GOLDEN}")
