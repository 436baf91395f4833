"""A minimal companion-side MAVLink client for the contract suite.

It knows only a connection string (pymavlink style, e.g. ``udpout:127.0.0.1:14551``) and
the contract constants; it never imports the SITL package, so the suite runs unchanged
against the patched ArduPilot. Time facts are read from the autopilot's own clock
(ATTITUDE.time_boot_ms, SERVO_OUTPUT_RAW.time_usec), never from the wall clock, so the
suite is right under --speedup and on a loaded machine; the wall clock only bounds how long
a test may wait.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from bimppi_link.link.endpoint import UDP_RCVBUF
from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    ARMING_DELAY_S,
    AUTOPILOT_COMPID,
    COMPANION_COMPID,
    DEFAULT_SYSID,
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_TYPE_ONBOARD_CONTROLLER,
)

WALL_TIMEOUT_S = float(os.environ.get("BIMPPI_CONTRACT_WALL_TIMEOUT", "20"))
FORCE = 21196


class ContractTimeoutError(AssertionError):
    pass


@dataclass
class Seen:
    """Everything received while waiting, in order, with the autopilot's clock (ms)."""

    messages: list[tuple[float, Any]] = field(default_factory=list)

    def of(self, mtype: str) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.messages if m.get_type() == mtype]

    def texts(self) -> list[str]:
        return [m.text for _, m in self.of("STATUSTEXT")]


class Autopilot:
    """The autopilot under test, seen from a companion."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.conn = mavutil.mavlink_connection(url, source_system=DEFAULT_SYSID,
                                               source_component=COMPANION_COMPID,
                                               autoreconnect=True)
        # Receive room as the companion has: at speedup 4 the telemetry comes at about 640
        # datagrams a second, and the kernel's default 208 KiB can overflow while this
        # process waits for a CPU under the suite; a lost COMMAND_ACK timed a SET_MODE test
        # out once in ten runs.
        sock = getattr(self.conn, "port", None)
        if isinstance(sock, socket.socket) and sock.type == socket.SOCK_DGRAM:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
        self.sysid = DEFAULT_SYSID
        self.ap_ms = 0.0  # the autopilot's clock, from the last ATTITUDE / SERVO_OUTPUT_RAW
        self.last_heartbeat: Any = None
        self._frame_time = int(time.monotonic() * 1e6)
        self.frames_sent = 0

    # --- plumbing -----------------------------------------------------------------------
    def close(self) -> None:
        self.conn.close()

    def hello(self) -> Any:
        """Announce ourselves until the autopilot's HEARTBEAT arrives; learn S."""
        deadline = time.monotonic() + WALL_TIMEOUT_S
        while time.monotonic() < deadline:
            self.conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
                                         0, 0, 0)
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
            if m is not None and m.get_srcComponent() == AUTOPILOT_COMPID:
                self.sysid = m.get_srcSystem()
                self.conn.mav.srcSystem = self.sysid
                self.last_heartbeat = m
                return m
        raise ContractTimeoutError(f"no HEARTBEAT from an autopilot at {self.url}")

    def _note(self, m: Any) -> None:
        t = m.get_type()
        if t == "ATTITUDE":
            self.ap_ms = max(self.ap_ms, float(m.time_boot_ms))
        elif t == "SERVO_OUTPUT_RAW":
            self.ap_ms = max(self.ap_ms, m.time_usec / 1000.0)
        elif t == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT_COMPID:
            self.last_heartbeat = m

    def recv(self, timeout: float = 0.05) -> Any:
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is None or m.get_type() == "BAD_DATA":
            return None
        if m.get_srcSystem() != self.sysid or m.get_srcComponent() != AUTOPILOT_COMPID:
            return None
        self._note(m)
        return m

    def pump(self, until: Callable[[Any, Seen], bool] | None = None,
             sim_s: float | None = None, stream: Sequence[float] | None = None,
             wall_s: float = WALL_TIMEOUT_S, what: str = "condition") -> Seen:
        """Receive (answering each ATTITUDE with a frame if `stream`) until `until(msg,
        seen)` is true or `sim_s` autopilot seconds passed; fail after `wall_s` wall."""
        seen = Seen()
        start_ms = None
        deadline = time.monotonic() + wall_s
        while True:
            if time.monotonic() > deadline:
                if until is None:
                    return seen
                raise ContractTimeoutError(f"timed out waiting for {what}; last messages: "
                                      f"{[m.get_type() for _, m in seen.messages[-10:]]}")
            m = self.recv()
            if m is None:
                continue
            seen.messages.append((self.ap_ms, m))
            if start_ms is None and self.ap_ms > 0:
                start_ms = self.ap_ms
            if stream is not None and m.get_type() == "ATTITUDE":
                self.frame(stream)
            if until is not None and until(m, seen):
                return seen
            if sim_s is not None and start_ms is not None \
                    and self.ap_ms - start_ms >= sim_s * 1000:
                if until is None:
                    return seen
                raise ContractTimeoutError(f"{what} did not happen within {sim_s} s "
                                      "(autopilot time)")

    # --- the actuator stream ------------------------------------------------------------
    def next_time_usec(self) -> int:
        self._frame_time = max(self._frame_time + 1, int(time.monotonic() * 1e6))
        return self._frame_time

    def frame(self, controls: Sequence[float], *, target: tuple[int, int] | None = None,
              group: int = ACTUATOR_GROUP, time_usec: int | None = None,
              source_component: int | None = None) -> int:
        tu = self.next_time_usec() if time_usec is None else time_usec
        ts, tc = target or (self.sysid, AUTOPILOT_COMPID)
        c = list(controls) + [0.0] * (8 - len(controls))
        mav = self.conn.mav
        own = mav.srcComponent
        if source_component is not None:  # v3: a sender that is not the companion
            mav.srcComponent = source_component
        try:
            mav.set_actuator_control_target_send(tu, group, ts, tc, c)
        finally:
            mav.srcComponent = own
        self.frames_sent += 1
        return tu

    def burst(self, controls: Sequence[float], n: int = 8) -> None:
        for _ in range(n):
            self.frame(controls)

    # --- commands -----------------------------------------------------------------------
    def command(self, command: int, params: Iterable[float], what: str = "") -> Any:
        p = list(params) + [0.0] * 7
        self.conn.mav.command_long_send(self.sysid, AUTOPILOT_COMPID, command, 0, *p[:7])
        seen = self.pump(lambda m, s: m.get_type() == "COMMAND_ACK" and m.command == command,
                         what=f"COMMAND_ACK for {what or command}")
        return seen.messages[-1][1]

    def command_streaming(self, command: int, params: Iterable[float],
                          stream: Sequence[float]) -> tuple[Any, Seen]:
        """A command sent while streaming frames in lockstep with ATTITUDE."""
        self.burst(stream, 6)
        p = list(params) + [0.0] * 7
        self.conn.mav.command_long_send(self.sysid, AUTOPILOT_COMPID, command, 0, *p[:7])
        seen = self.pump(lambda m, s: m.get_type() == "COMMAND_ACK" and m.command == command,
                         stream=stream, what=f"COMMAND_ACK for {command}")
        return seen.messages[-1][1], seen

    def set_mode(self, custom_mode: int) -> Any:
        return self.command(MAV_CMD_DO_SET_MODE, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                  custom_mode], f"DO_SET_MODE {custom_mode}")

    def arm(self, arm: bool = True, force: bool = False) -> Any:
        """Arm (or disarm); an accepted arming also waits out ArduCopter's arming delay, in
        which every output stays at 1500 (docs/contract.md), so the caller sees the mode's
        real outputs."""
        ack = self.command(MAV_CMD_COMPONENT_ARM_DISARM,
                           [1.0 if arm else 0.0, FORCE if force else 0.0], "ARM_DISARM")
        if arm and ack.result == MAV_RESULT_ACCEPTED:
            self.pump(sim_s=ARMING_DELAY_S + 0.2)
        return ack

    def interval(self, msg_id: int, hz: float) -> Any:
        us = -1 if hz < 0 else (0 if hz == 0 else 1e6 / hz)
        return self.command(MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, us], f"interval {msg_id}")

    def rc_throttle(self, pwm: int) -> None:
        """RC_CHANNELS_OVERRIDE of the throttle only (0 releases; 65535 = leave alone)."""
        self.conn.mav.rc_channels_override_send(self.sysid, AUTOPILOT_COMPID, 65535, 65535,
                                                pwm, 65535, 65535, 65535, 65535, 65535)

    def wait_heartbeat(self, pred: Callable[[Any], bool], what: str,
                       stream: Sequence[float] | None = None,
                       sim_s: float | None = None) -> Any:
        seen = self.pump(lambda m, s: m.get_type() == "HEARTBEAT" and pred(m), stream=stream,
                         sim_s=sim_s, what=what)
        return seen.messages[-1][1]


def armed(hb: Any) -> bool:
    return bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
