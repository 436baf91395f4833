"""Helpers for the SITL unit tests (a plain module: tests/sitl has no __init__.py, so
that the folder name never shadows the real `sitl` package): deterministic, headless, no
sockets, no timing."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from bimppi_link import schema
from bimppi_link.protocol import ARMING_DELAY_S
from sitl import config as sim_config
from sitl.config import Resolved, SimConfig
from sitl.physics import Physics
from sitl.sim import SimVehicle

QUIET: dict[str, Any] = {
    "disturbance": {"amplitude_rad_s2": 0.0, "shift_rad_s2": 0.0},
    "pipe": {"friction_coefficient": 0.0, "viscous_nm_s_rad": 0.0},
    "motors": {"time_constant_s": 0.0, "reversal_s": 0.0},
    "physics": {"drag_n_s_m": 0.0, "angular_drag_nm_s_rad": 0.0},
    "estimator": {"delay_s": 0.0, "attitude_noise_rad": 0.0, "rate_noise_rad_s": 0.0,
                  "position_noise_m": 0.0, "velocity_noise_m_s": 0.0},
}


def make_config(**overrides: Any) -> SimConfig:
    return sim_config.from_mapping(schema.deep_merge(QUIET, overrides))


def make_physics(seed: int = 0, **overrides: Any) -> Physics:
    return Physics(Resolved.of(make_config(**overrides)), seed)


def pwm_for_force(phys: Physics, force: float) -> float:
    """The (fractional) PWM that gives `force` N on the simulated motor curve."""
    return 1500.0 + phys.curve.pwm_offset(force)



def arm_past_delay(v: SimVehicle) -> None:
    """Arm (forced) and tick through the arming delay, inside which every failsafe
    disarms (ArduCopter's in_arming_delay)."""
    v.autopilot.arm(True, v.t_us, force=True)
    while v.autopilot.t_us - v.autopilot.armed_at_us < ARMING_DELAY_S * 1e6:
        v.tick()


def pressing_in_reverse(name: str, duration_s: float, *more_steps: str) -> str:
    """A scenario: inverted on the floor under the pipe, REVERSE climbs onto the underside
    and presses on at 1620 us (the start of bottom-top-start); then `more_steps` (YAML
    flow mappings, one per step)."""
    steps = ["{at: 1.0, arm: true}", "{after: 2.5, rc: {throttle: 1540}}",
             "{after: 0.8, rc: {throttle: 1490}}", "{when_contact: pipe, rc: {throttle: 1620}}",
             *more_steps]
    return (f"name: {name}\nduration_s: {duration_s:g}\n"
            "start: {where: floor, position: [0.0, 0.0, 0.0], inverted: true, mode: REVERSE}\n"
            "steps:\n" + "".join(f"  - {step}\n" for step in steps))



def inspect_with_the_pipeline(v: SimVehicle, seconds: float, amplitude_deg: float,
                              omega_rad_s: float) -> Iterator[int]:
    """On the pipe in INSPECT: the companion's pipeline (tuned) streams at 250 Hz toward
    amplitude_deg * sin(omega t); the stream stops for 0.3 s at 40 % of the run (HOLD,
    resume). Yields each tick's index after the tick."""
    from bimppi_link import config
    from bimppi_link.pipeline import InspectionPipeline
    from bimppi_link.protocol import ACTUATOR_GROUP, AUTOPILOT_COMPID, CopterMode

    pipe = InspectionPipeline(config.load("tuned"))
    ap = v.autopilot
    ap.arm(True, v.t_us, force=True)
    gap = (round(seconds * 0.4 * 500), round(seconds * 0.4 * 500) + 150)
    for i in range(round(seconds * 1e6 / v.tick_us)):
        if i % 2 == 0 and not gap[0] <= i < gap[1]:
            e = v.estimate
            ref = math.radians(amplitude_deg) * math.sin(omega_rad_s * i * v.tick_us * 1e-6)
            out = pipe.step(e.roll, e.rollspeed, ref, 0.0, 0.004, pipe.contact_push)
            ap.on_frame(v.t_us, ap.sysid, AUTOPILOT_COMPID, ACTUATOR_GROUP, v.t_us,
                        [*out.controls, 0.0, 0.0, 0.0, 0.0])
        if i == 40:
            ap.set_mode(int(CopterMode.INSPECT), v.t_us)
        v.tick()
        yield i
