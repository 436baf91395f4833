"""The ground station's one MAVLink connection (the shell around the pure cores).

Identity: sysid configurable (default 255), compid 190; MAVLink 2; optional signing of
everything sent. A HEARTBEAT (MAV_TYPE_GCS) goes out at once and every second, so that a
companion listening with `udpin` learns where to answer.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect: MAVLink 2 only

from pymavlink import mavutil

from ..protocol import (
    COMPANION_COMPID,
    DEFAULT_GCS_SYSID,
    GCS_COMPID,
    MAV_AUTOPILOT_INVALID,
    MAV_TYPE_GCS,
)
from .commands import Command, Text, Verdict, interpret_ack, pick_reason

DEFAULT_URL = "udpout:127.0.0.1:14550"
HEARTBEAT_PERIOD_S = 1.0
REASON_GRACE_S = 0.5  # after a refusal, how long to wait for the STATUSTEXT that explains it


class GcsConnection:
    def __init__(self, url: str = DEFAULT_URL, sysid: int = DEFAULT_GCS_SYSID,
                 signing_key: bytes | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"--sysid: must be 1..255, got {sysid}")
        self.url = url
        self.sysid = sysid
        self.clock = clock
        self.conn: Any = mavutil.mavlink_connection(
            url, source_system=sysid, source_component=GCS_COMPID, dialect="ardupilotmega",
            autoreconnect=True)
        self.conn.mav.robust_parsing = True
        if signing_key is not None:
            # Sign everything we send. Telemetry from the vehicle may come unsigned (the
            # autopilot link often is): accept it; the companion is the one that checks.
            self.conn.setup_signing(signing_key, sign_outgoing=True,
                                    allow_unsigned_callback=lambda _mav, _msgid: True)
        self._last_hb = -1e9
        self.target_sysid: int | None = None

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> GcsConnection:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- sending ---------------------------------------------------------------------------
    def heartbeat_if_due(self) -> None:
        now = self.clock()
        if now - self._last_hb >= HEARTBEAT_PERIOD_S:
            self._last_hb = now
            self.conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def send_command(self, command: Command, target_sysid: int, confirmation: int = 0) -> None:
        self.conn.mav.command_long_send(target_sysid, COMPANION_COMPID, command.command,
                                        confirmation, *command.params)

    # -- receiving -------------------------------------------------------------------------
    def recv(self, timeout: float) -> Any | None:
        """One message (or None after `timeout` s), keeping our HEARTBEAT going."""
        self.heartbeat_if_due()
        return self.conn.recv_match(blocking=True, timeout=max(0.0, min(timeout,
                                                                        HEARTBEAT_PERIOD_S)))

    def wait_companion(self, timeout: float, sink: Callable[[Any, float], None] | None = None
                       ) -> int | None:
        """Wait for the companion's HEARTBEAT; return its sysid (the vehicle's S)."""
        deadline = self.clock() + timeout
        while (left := deadline - self.clock()) > 0:
            msg = self.recv(left)
            if msg is None:
                continue
            if sink is not None:
                sink(msg, self.clock())
            if (msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == COMPANION_COMPID
                    and self.target_sysid in (None, msg.get_srcSystem())):
                self.target_sysid = msg.get_srcSystem()
                return self.target_sysid
        return None

    def run_command(self, command: Command, timeout: float = 3.0,
                    on_text: Callable[[Text], None] | None = None) -> Verdict:
        """Send `command` to the companion and wait for its COMMAND_ACK (and, on refusal,
        for the STATUSTEXT that gives the reason)."""
        if self.target_sysid is None:
            raise RuntimeError("no companion yet: call wait_companion first")
        target = self.target_sysid
        texts: list[Text] = []
        self.send_command(command, target)
        deadline = self.clock() + timeout
        result: int | None = None
        while (left := deadline - self.clock()) > 0:
            msg = self.recv(left)
            if msg is None:
                continue
            kind = msg.get_type()
            if msg.get_srcSystem() != target:
                continue
            if kind == "STATUSTEXT":
                text = Text(self.clock(), msg.get_srcComponent(), msg.severity,
                            str(msg.text).split("\x00", 1)[0])
                texts.append(text)
                if on_text is not None:
                    on_text(text)
            elif (kind == "COMMAND_ACK" and msg.get_srcComponent() == COMPANION_COMPID
                  and msg.command == command.command and _for_us(msg, self.sysid)):
                if msg.result == 5:  # IN_PROGRESS: a final ACK follows
                    continue
                result = int(msg.result)
                break
        if result is not None and result != 0 and not pick_reason(texts, COMPANION_COMPID):
            grace = self.clock() + REASON_GRACE_S
            while (left := grace - self.clock()) > 0:
                msg = self.recv(left)
                if (msg is not None and msg.get_type() == "STATUSTEXT"
                        and msg.get_srcSystem() == target
                        and msg.get_srcComponent() == COMPANION_COMPID):
                    texts.append(Text(self.clock(), COMPANION_COMPID, msg.severity,
                                      str(msg.text).split("\x00", 1)[0]))
                    break
        reason = pick_reason(texts, COMPANION_COMPID) if result not in (None, 0) else None
        return interpret_ack(command, result, reason)


def _for_us(ack: Any, sysid: int) -> bool:
    """COMMAND_ACK's target fields are MAVLink 2 extensions: 0 means 'not filled in'."""
    target_system = getattr(ack, "target_system", 0) or 0
    target_component = getattr(ack, "target_component", 0) or 0
    return target_system in (0, sysid) and target_component in (0, GCS_COMPID)
