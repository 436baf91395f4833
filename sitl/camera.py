"""The simulated payload: a camera component beside the autopilot (MAVLink camera protocol).

It answers as its own component, MAV_COMP_ID_CAMERA (protocol.CAMERA_COMPID, 100) of the
vehicle's system, on whichever link asked. MAV_CMD_IMAGE_START_CAPTURE for one image
(param3 = 1) gets a COMMAND_ACK (ACCEPTED) and then CAMERA_IMAGE_CAPTURED with the true
attitude at the moment of the capture (q, NED/FRD as ArduPilot reports it), the image's
index and a file name.
Every capture is recorded (`captures`) with the true unwrapped roll about the pipe, so a
test can compare what the companion believed at its trigger with where the vehicle was.

As the protocol asks, the capture sequence number (param4) makes a retransmitted command
harmless: the same number again is acknowledged and its capture reported again, not taken
twice. Interval and multi-image capture (param3 != 1) are answered UNSUPPORTED. There is no
camera HEARTBEAT: the companion talks to the autopilot's component and must not take a
second heartbeat of the system for the autopilot's.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link.protocol import (
    CAMERA_COMPID,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
)

from .physics import ardupilot_euler

CAPTURE_SUCCEEDED = 1  # CAMERA_IMAGE_CAPTURED.capture_result
# The log line of a capture, and its reader (the demo and the tests judge a job by it).
_CAPTURE_LINE = re.compile(r"camera: image (\d+) \(sequence (-?\d+)\) at roll (-?[\d.]+) deg")


def captures_in_log(text: str) -> dict[int, float]:
    """sequence -> the true unwrapped roll (deg) of its capture, from a SITL log's text."""
    return {int(seq): float(roll) for _, seq, roll in _CAPTURE_LINE.findall(text)}


@dataclass(frozen=True)
class Capture:
    """One image taken: when, where the vehicle truly was, and who asked."""

    index: int  # image_index, from 0
    sequence: int  # the command's capture sequence number (param4)
    t_us: int  # simulated time
    phi_rad: float  # true roll about the pipe, unwrapped (0 on top)
    roll_rad: float  # true roll as ArduPilot reports it, (-pi, pi]
    q_ned: tuple[float, ...]  # true attitude, body FRD -> world NED (w, x, y, z)
    requester: tuple[int, int]  # (system, component) of the command

    @property
    def file_url(self) -> str:
        return f"sitl://camera/img{self.index:04d}.jpg"


def ned_quaternion(q_nwu: tuple[float, float, float, float]) -> tuple[float, ...]:
    """The body (FLU) -> world (NWU) quaternion as body (FRD) -> world (NED): a rotation by
    pi about x on both sides keeps w and x and negates y and z."""
    w, x, y, z = q_nwu
    return (w, x, -y, -z)


class Camera:
    def __init__(self, sysid: int, log: Callable[[str], None] | None = None) -> None:
        self.sysid = sysid
        self.log = log or (lambda s: None)
        self.captures: list[Capture] = []
        self._by_sequence: dict[tuple[tuple[int, int], int], Capture] = {}
        self._mav: dict[int, Any] = {}  # one MAVLink encoder per link (its own sequence)

    def addressed(self, msg: Any) -> bool:
        """True for a command to this component (the autopilot's filter drops it)."""
        return msg.target_component == CAMERA_COMPID \
            and msg.target_system in (0, self.sysid)

    def _encoder(self, link: Any) -> Any:
        mav = self._mav.get(id(link))
        if mav is None:
            mav = self._mav[id(link)] = mavlink2.MAVLink(link, self.sysid, CAMERA_COMPID)
        return mav

    def command(self, link: Any, msg: Any, vehicle: Any) -> None:
        """Answer one COMMAND_LONG/COMMAND_INT addressed to the camera on `link`."""
        mav = self._encoder(link)
        requester = (msg.get_srcSystem(), msg.get_srcComponent())
        result, capture = self._execute(msg.command, [msg.param1, msg.param2, msg.param3,
                                                      msg.param4], requester, vehicle)
        mav.command_ack_send(msg.command, result, 0, 0, *requester)
        if capture is not None:
            mav.camera_image_captured_send(
                capture.t_us // 1000, 0, 0, 0, 0, 0, 0, list(capture.q_ned),
                capture.index, CAPTURE_SUCCEEDED, capture.file_url.encode())

    def _execute(self, command: int, p: list[float], requester: tuple[int, int],
                 vehicle: Any) -> tuple[int, Capture | None]:
        if command != MAV_CMD_IMAGE_START_CAPTURE:
            return MAV_RESULT_UNSUPPORTED, None
        if not all(math.isfinite(x) for x in p):
            return MAV_RESULT_DENIED, None
        if round(p[2]) != 1:
            return MAV_RESULT_UNSUPPORTED, None  # only single captures
        sequence = round(p[3])
        key = (requester, sequence)
        if sequence > 0 and key in self._by_sequence:
            return MAV_RESULT_ACCEPTED, self._by_sequence[key]  # a retransmission
        phys = vehicle.physics
        capture = Capture(len(self.captures), sequence, phys.t_us, phys.roll_unwrapped,
                          ardupilot_euler(phys.q)[0], ned_quaternion(phys.q), requester)
        self.captures.append(capture)
        if sequence > 0:
            self._by_sequence[key] = capture
        self.log(f"sitl: [{phys.t_us / 1e6:9.3f}] camera: image {capture.index} (sequence "
                 f"{sequence}) at roll {math.degrees(capture.phi_rad):.2f} deg")
        return MAV_RESULT_ACCEPTED, capture
