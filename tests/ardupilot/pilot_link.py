"""The pilot's side of a run against ArduCopter SITL, and a cuttable companion link.

PilotLink is the ground station on ArduPilot's SERIAL1 (the harness's gcs_url): a reader
thread keeps the latest HEARTBEAT, EXTENDED_SYS_STATE and every STATUSTEXT, so a test can
send commands and wait for conditions without losing messages in between. The sticks are
not sent here but on SITL's RC input (ArduPilotSitl.send_pilot_rc), so that SIM_RC_FAIL
can take them away.

LinkCut is a UDP relay between ArduPilot's SERIAL0 (a udpclient sending to a fixed port)
and the companion (udpin on another port); `cut()` drops every datagram both ways until
`restore()`: the companion's link to the autopilot goes dead and comes back, as a loose
connector or a restarted serial bridge would do.
"""

from __future__ import annotations

import os
import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_RESULT_ACCEPTED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MSG_EXTENDED_SYS_STATE = 245
FORCE_DISARM = 21196

STABILIZE, REVERSE, INSPECT = 0, 50, 51
# ArduPilot's SYSID_MYGCS default: only this system's heartbeats keep its GCS failsafe away
GCS_SYSID = 255
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8


@dataclass
class Seen:
    mode: int | None = None
    armed: bool | None = None
    landed_state: int | None = None
    texts: list[tuple[float, str]] = field(default_factory=list)  # (monotonic, text)
    acks: list[tuple[int, int]] = field(default_factory=list)  # (command, result)


class PilotLink:
    """The ground station on ArduPilot's second link (source 1/190, as the suites)."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=190)
        self.seen = Seen()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        # the ground station ArduPilot's GCS failsafe watches: heartbeats as GCS_SYSID,
        # sent from the reader thread while `gcs_heartbeats` is on
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        self._gcs = mavlink2.MAVLink(self.conn, srcSystem=GCS_SYSID, srcComponent=190)
        self._gcs_on = threading.Event()
        self._gcs_sent = 0.0

    def start(self, timeout: float = 30.0) -> PilotLink:
        hb = self.conn.wait_heartbeat(timeout=timeout)
        if hb is None:
            raise AssertionError("no HEARTBEAT on the pilot's link")
        self._thread.start()
        self.conn.mav.command_long_send(1, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                        MSG_EXTENDED_SYS_STATE, 200_000, 0, 0, 0, 0, 0)
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2)
        self.conn.close()

    def gcs_heartbeats(self, on: bool) -> None:
        """Heartbeats as ArduPilot's ground station (1 Hz) on, or off: a lost GCS."""
        if on:
            self._gcs_on.set()
        else:
            self._gcs_on.clear()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._gcs_on.is_set() and time.monotonic() - self._gcs_sent >= 1.0:
                self._gcs_sent = time.monotonic()
                self._gcs.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            t = m.get_type()
            with self._lock:
                if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                    self.seen.mode = int(m.custom_mode)
                    self.seen.armed = bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
                elif t == "EXTENDED_SYS_STATE":
                    self.seen.landed_state = int(m.landed_state)
                elif t == "STATUSTEXT":
                    self.seen.texts.append((time.monotonic(), str(m.text)))
                elif t == "COMMAND_ACK":
                    self.seen.acks.append((int(m.command), int(m.result)))

    # --- waiting -------------------------------------------------------------------------
    def wait(self, cond: Callable[[Seen], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if cond(self.seen):
                    return True
            time.sleep(0.05)
        return False

    def texts(self, since: float = 0.0) -> list[str]:
        with self._lock:
            return [t for at, t in self.seen.texts if at >= since]

    def wait_text(self, needle: str, timeout: float, since: float = 0.0) -> str | None:
        found: list[str] = []

        def has(_s: Seen) -> bool:
            found[:] = [t for at, t in _s.texts if at >= since and needle in t]
            return bool(found)

        return found[0] if self.wait(has, timeout) else None

    # --- commands ------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout: float = 3.0,
                tries: int = 3) -> int | None:
        """COMMAND_LONG to the autopilot; its COMMAND_ACK result (None: no answer)."""
        p = (list(params) + [0.0] * 7)[:7]
        for _ in range(tries):
            with self._lock:
                start = len(self.seen.acks)
            self.conn.mav.command_long_send(1, 1, command, 0, *p)
            if self.wait(lambda s, start=start: self._ack(s, command, start) is not None,
                         timeout):
                return self._ack(self.seen, command, start)
        return None

    @staticmethod
    def _ack(seen: Seen, command: int, start: int) -> int | None:
        results = [r for c, r in seen.acks[start:] if c == command]
        return results[0] if results else None

    def set_mode(self, custom_mode: int, timeout: float = 10.0) -> bool:
        result = self.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                              custom_mode)
        return result == MAV_RESULT_ACCEPTED and self.wait(
            lambda s: s.mode == custom_mode, timeout)

    def arm(self, arm: bool = True, force: bool = False) -> tuple[bool, list[str]]:
        """(accepted, the autopilot's texts meanwhile: the refusal's reason)."""
        since = time.monotonic()
        result = self.command(MAV_CMD_COMPONENT_ARM_DISARM, 1 if arm else 0,
                              FORCE_DISARM if force else 0)
        ok = result == MAV_RESULT_ACCEPTED and self.wait(lambda s: s.armed is arm, 5.0)
        time.sleep(0.3)  # the reason's STATUSTEXT may follow the ACK
        return ok, self.texts(since)

    def set_param(self, name: str, value: float, timeout: float = 5.0) -> None:
        for _ in range(3):
            self.conn.mav.param_set_send(1, 1, name.encode(), float(value), 9)
            end = time.monotonic() + timeout / 3
            while time.monotonic() < end:
                # the reader thread owns recv; ask for the value back and compare
                time.sleep(0.2)
                self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
                if self._param_is(name, value):
                    return
        raise AssertionError(f"ArduCopter did not take {name} = {value}")

    def _param_is(self, name: str, value: float) -> bool:
        m = self.conn.messages.get("PARAM_VALUE")
        return m is not None and m.param_id == name and abs(m.param_value - value) < 1e-3


class LinkCut:
    """UDP relay: ArduPilot (udpclient to `listen_port`) <-> companion (udpin on
    `companion_port`). Loopback only; `cut()` / `restore()` switch every datagram off/on."""

    def __init__(self, listen_port: int, companion_port: int) -> None:
        self.companion = ("127.0.0.1", companion_port)
        self.ap_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ap_side.bind(("127.0.0.1", listen_port))
        self.node_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.node_side.bind(("127.0.0.1", 0))
        self.autopilot: Any = None  # ArduPilot's address, learnt from its first datagram
        self.passing = threading.Event()
        self.passing.set()
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def cut(self) -> None:
        self.passing.clear()

    def restore(self) -> None:
        self.passing.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.ap_side.close()
        self.node_side.close()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.ap_side, selectors.EVENT_READ)
        sel.register(self.node_side, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(0.1):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                data, addr = sock.recvfrom(65535)
                if sock is self.ap_side:
                    self.autopilot = addr
                if not self.passing.is_set():
                    self.dropped += 1
                    continue
                if sock is self.ap_side:
                    self.node_side.sendto(data, self.companion)
                elif self.autopilot is not None:
                    self.ap_side.sendto(data, self.autopilot)
        sel.close()
