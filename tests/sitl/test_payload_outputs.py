"""The SITL autopilot obeys a job's relay and servo payload commands over its real UDP
link: DO_SET_RELAY and DO_SET_SERVO acknowledged, recorded with the true roll; nonsense
denied."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from bimppi_link.protocol import (
    AUTOPILOT_COMPID,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_DO_SET_SERVO,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
)
from tests.sitl.test_camera import Rig


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def _ack(rig: Rig, command: int, p1: float, p2: float) -> int:
    peer = rig.companion
    peer.send(peer.mav.command_long_encode(1, AUTOPILOT_COMPID, command, 0, p1, p2, 0.0, 0.0,
                                           0.0, 0.0, 0.0))
    [ack] = [m for m in peer.answers(rig.server, 1) if m.get_type() == "COMMAND_ACK"]
    assert ack.command == command and ack.get_srcComponent() == AUTOPILOT_COMPID
    return int(ack.result)


def test_relay_and_servo_commands_are_acknowledged_and_recorded_with_the_true_roll(
        rig: Rig) -> None:
    for _ in range(20):
        rig.server.step()
    assert _ack(rig, MAV_CMD_DO_SET_RELAY, 2, 1) == MAV_RESULT_ACCEPTED
    assert _ack(rig, MAV_CMD_DO_SET_SERVO, 9, 1900) == MAV_RESULT_ACCEPTED
    outs = rig.server.payload_outputs
    assert [(o.command, o.number, o.value) for o in outs] == \
        [(MAV_CMD_DO_SET_RELAY, 2, 1), (MAV_CMD_DO_SET_SERVO, 9, 1900)]
    assert outs[0].phi_rad == rig.vehicle.physics.roll_unwrapped
    assert math.degrees(outs[0].phi_rad) == pytest.approx(40.0, abs=2.0)


@pytest.mark.parametrize(("command", "p1", "p2"), [
    (MAV_CMD_DO_SET_RELAY, 2, 0.5), (MAV_CMD_DO_SET_RELAY, 2, 3), (MAV_CMD_DO_SET_RELAY, -1, 1),
    (MAV_CMD_DO_SET_SERVO, 9, 0), (MAV_CMD_DO_SET_SERVO, 9.5, 1600),
    (MAV_CMD_DO_SET_RELAY, math.nan, 1),
])
def test_nonsense_is_denied_and_not_recorded(rig: Rig, command: int, p1: float,
                                             p2: float) -> None:
    assert _ack(rig, command, p1, p2) == MAV_RESULT_DENIED
    assert rig.server.payload_outputs == []
