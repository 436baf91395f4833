"""The scripted pilot's scenario for each of the demo's plans, as data (sitl/pilot.py reads
it; docs/sitl.md describes the format).

The pilot owns the sticks and the R flights to and from the floor; the demo (the ground
station) arms and commands the companion. The stick in I is the RC collective the
companion's plan guard checks (a pilot taking over in REVERSE flies on it):
hold_pwm(HOLD_COLLECTIVE_PWM) = 1175 us on every motor, about 1.9 m g.
"""

from __future__ import annotations

from typing import Any

import yaml

from .protocol import PLAN_NAMES, RC_PWM_MIN, CopterMode, PlanKind

HOLD_COLLECTIVE_PWM = 1650  # RC3 while the companion has INSPECT
STICK_DOWN = {"rc": {"throttle": RC_PWM_MIN}}
# bottom-top: take off inverted, coast up, and raise the push just before the touch (at
# 3.2 s after the climb), not on seeing contact: a touch at a push below m g bounces, and the
# pilot may not see a one-tick contact.
CLIMB_PWM = 1540  # inverted climb
COAST_UP_PWM = 1490
TOUCH_PUSH_PWM = 1620  # push > m g against the underside
# top-bottom: leave the underside in R, coast down inverted, land on the top gear.
LEAVE_PWM = 1450
COAST_DOWN_PWM = 1485
ENDLESS_S = 100000  # the demo stops the SITL; the scenario never ends by itself


def _step(when: dict[str, Any], note: str, **action: Any) -> dict[str, Any]:
    return {**when, **action, "note": note}


def scenario(plan: str) -> dict[str, Any]:
    """The scenario for `plan` (a PLAN_NAMES value of an inspection plan)."""
    full, top_bottom, bottom_top = (PLAN_NAMES[k] for k in (
        PlanKind.FULL_PERIMETER, PlanKind.TOP_TO_BOTTOM, PlanKind.BOTTOM_TO_TOP))
    if plan == bottom_top:
        return {
            "name": f"demo-{plan}",
            "description": "take off inverted in R, reach the pipe's underside, I to the top, N",
            "duration_s": ENDLESS_S,
            "start": {"where": "floor", "position": [0.0, 0.0, 0.0], "inverted": True,
                      "mode": CopterMode.REVERSE.name},
            "steps": [
                _step({"at": 1.0}, "arm in REVERSE", arm=True),
                _step({"after": 2.5}, "climb inverted (motors run 2 s after arming)",
                      rc={"throttle": CLIMB_PWM}),
                _step({"after": 0.8}, "coast up", rc={"throttle": COAST_UP_PWM}),
                _step({"at": 5.1}, "nearly there: push > m g", rc={"throttle": TOUCH_PUSH_PWM},
                      ramp_s=0.1),
                _step({"when_mode": CopterMode.STABILIZE.name},
                      "back in N on top: throttle down", **STICK_DOWN),
            ],
        }
    if plan == full:
        tail = [_step({"when_mode": CopterMode.STABILIZE.name}, "back in N: throttle down",
                      **STICK_DOWN)]
    elif plan == top_bottom:
        tail = [
            _step({"when_mode": CopterMode.REVERSE.name, "after": 0.5}, "R: leave the pipe",
                  rc={"throttle": LEAVE_PWM}),
            _step({"when_contact": "air", "after": 0.5}, "coast down inverted",
                  rc={"throttle": COAST_DOWN_PWM}),
            _step({"when_contact": "floor"}, "on the floor, throttle down", **STICK_DOWN),
            _step({"after": 1.0}, "disarm", arm=False),
        ]
    else:
        raise ValueError(f"plan: expected {full}, {top_bottom} or {bottom_top}, got {plan!r}")
    return {
        "name": f"demo-{plan}",
        "description": f"landed on the pipe top; the ground station arms; {plan} inspection",
        "duration_s": ENDLESS_S,
        "start": {"where": "pipe", "phi_deg": 0, "mode": CopterMode.STABILIZE.name,
                  "throttle": RC_PWM_MIN},
        "steps": [
            _step({"when_mode": CopterMode.INSPECT.name},
                  "companion has INSPECT: RC collective up for the plan guard",
                  rc={"throttle": HOLD_COLLECTIVE_PWM}, ramp_s=0.5),
            *tail,
        ],
    }


def scenario_yaml(plan: str) -> str:
    return yaml.safe_dump(scenario(plan), sort_keys=False)
