"""The SITL vehicle's radio failsafe, as the patched ArduCopter's (bimppi.parm FS_THR_ENABLE 3
with patch 0005; the same runs against the real firmware in
tests/ardupilot/test_operations_on_ardupilot.py): REVERSE and INSPECT continue, the stock
modes land, and the sticks read as centred at the last good collective."""

from __future__ import annotations

import math

from sitl_helpers import arm_past_delay, make_config, pressing_in_reverse

from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    ARMING_DELAY_S,
    RC_CHANNEL_ROLL,
    RC_CHANNEL_THROTTLE,
    CopterMode,
)
from sitl import headless, pilot
from sitl.physics import Contact
from sitl.sim import SimVehicle

# bottom-top-start up to the push on the underside, then the receiver's link goes
REVERSE_SCENARIO = pressing_in_reverse(
    "rc-loss-in-reverse", 14, "{after: 2.0, rc_lost: true, note: the receiver's link goes}",
    '{after: 0.5, rc: {throttle: 1000}, note: "stale: the vehicle must not see it"}')


def texts(v: SimVehicle) -> list[str]:
    return [t for _, t in v.autopilot.drain_texts()]


def test_rc_loss_under_the_pipe_in_reverse_continues_on_the_last_collective(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "s.yaml"
    path.write_text(REVERSE_SCENARIO)
    v, _ = headless.run_scenario(pilot.load(path), seed=0)
    ap = v.autopilot
    said = texts(v)
    assert ap.rc_lost and ap.armed
    assert ap.mode == CopterMode.REVERSE, CopterMode(ap.mode).name
    assert "Radio Failsafe - Continuing" in said, said
    assert ap.channels()[RC_CHANNEL_THROTTLE - 1] == 1620  # not the 1000 sent after
    assert v.physics.contact is Contact.PIPE
    roll = math.degrees(v.physics.roll_unwrapped) % 360.0
    assert abs(roll - 180.0) < 10.0, roll


def test_rc_loss_centres_the_sticks_and_restoring_gives_them_back() -> None:
    v = SimVehicle(make_config(), 0, None)
    ap = v.autopilot
    ap.set_rc({RC_CHANNEL_ROLL: 1700, RC_CHANNEL_THROTTLE: 1400})
    ap.set_rc_lost(True)
    assert ap.channels()[RC_CHANNEL_ROLL - 1] == 1500
    assert ap.channels()[RC_CHANNEL_THROTTLE - 1] == 1400
    ap.set_rc_lost(False)
    assert ap.channels()[RC_CHANNEL_ROLL - 1] == 1700
    assert "Radio Failsafe Cleared" in texts(v)


def test_rc_loss_in_inspect_continues() -> None:
    v = SimVehicle(make_config(), 0, None)
    ap = v.autopilot
    ap.arm(True, v.t_us, force=True)
    # the companion's stream past the arming delay (inside it every failsafe disarms)
    for k in range(round(ARMING_DELAY_S * 1e6 / v.tick_us) + 40):
        ap.on_frame(v.t_us, 1, 1, ACTUATOR_GROUP, 10_000 + v.t_us, [-0.6] * 4 + [0] * 4)
        v.tick()
        del k
    assert ap.set_mode(int(CopterMode.INSPECT), v.t_us)[1] is None
    texts(v)
    ap.set_rc_lost(True)
    assert ap.mode == CopterMode.INSPECT and ap.armed
    assert texts(v) == ["Radio Failsafe - Continuing"]


def test_rc_loss_in_a_stock_mode_lands_or_disarms_when_landed() -> None:
    v = SimVehicle(make_config(), 0, None)
    ap = v.autopilot
    arm_past_delay(v)
    ap.land_complete = False  # flying
    ap.set_rc_lost(True)
    assert ap.mode == CopterMode.LAND and ap.armed
    assert "Radio Failsafe" in texts(v)
    v2 = SimVehicle(make_config(), 0, None)
    arm_past_delay(v2)  # armed on the ground: landed
    v2.autopilot.set_rc_lost(True)
    assert not v2.autopilot.armed
    assert "Radio Failsafe - Disarming" in texts(v2)
