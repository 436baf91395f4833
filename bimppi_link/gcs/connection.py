"""The ground station's one MAVLink connection (the shell around the pure cores).

Identity: sysid configurable (default 255), compid 190; MAVLink 2; optional signing of
everything sent. A HEARTBEAT (MAV_TYPE_GCS) goes out at once and every second, so that a
companion listening with `udpin` learns where to answer.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable, Sequence
from typing import Any

from ..accounting import InputCounts
from ..link.endpoint import Endpoint
from ..link.signing import SignatureChecker
from ..protocol import (
    COMPANION_COMPID,
    DEFAULT_GCS_SYSID,
    GCS_COMPID,
    MAV_AUTOPILOT_INVALID,
    MAV_TYPE_GCS,
    MISSION_TIMEOUT_S,
)
from .commands import Command, Verdict
from .job_upload import UploadTracker, send
from .tracker import AckTracker

DEFAULT_URL = "udpout:127.0.0.1:14550"
HEARTBEAT_PERIOD_S = 1.0


class GcsConnection:
    def __init__(self, url: str = DEFAULT_URL, sysid: int = DEFAULT_GCS_SYSID,
                 signing_key: bytes | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 telemetry_urls: Sequence[str] = ()) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"--sysid: must be 1..255, got {sysid}")
        self.url = url
        self.sysid = sysid
        self.clock = clock
        # Every datagram is counted by outcome (c.inputs, bimppi_link/accounting.py).
        self.conn = Endpoint(url, sysid=sysid, compid=GCS_COMPID, name="GCS")
        # Read-only extra links (the autopilot's telemetry port, a router or MAVProxy --out):
        # merged into what recv() returns; commands always go on `url`.
        self.extra: list[Endpoint] = []
        try:
            for u in telemetry_urls:
                self.extra.append(Endpoint(u, sysid=sysid, compid=GCS_COMPID,
                                           name="telemetry"))
        except OSError:
            self.close()
            raise
        if signing_key is not None:
            # Sign everything we send. Telemetry from the vehicle may come unsigned (the
            # autopilot link often is): accept it; the companion is the one that checks,
            # but its answers to our commands must be signed (AckTracker.require_signed).
            # The check that marks the companion's frames signed is one a forgery cannot
            # poison (pymavlink's can: see link/signing.py).
            SignatureChecker(signing_key).install(self.conn)
        self.signing = signing_key is not None
        self._last_hb = -1e9
        self.target_sysid: int | None = None

    @property
    def links(self) -> list[Endpoint]:
        return [self.conn, *self.extra]

    def input_counts(self) -> InputCounts:
        total = InputCounts()
        for c in self.links:
            total = total.add(c.inputs)
        return total

    def close(self) -> None:
        for c in self.links:
            c.close()

    def __enter__(self) -> GcsConnection:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- sending ---------------------------------------------------------------------------
    def heartbeat_if_due(self) -> None:
        now = self.clock()
        if now - self._last_hb >= HEARTBEAT_PERIOD_S:
            self._last_hb = now
            for c in self.links:
                c.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def send_command(self, command: Command, target_sysid: int, confirmation: int = 0) -> None:
        self.conn.mav.command_long_send(target_sysid, command.target_compid, command.command,
                                        confirmation, *command.params)

    # -- receiving -------------------------------------------------------------------------
    def recv(self, timeout: float) -> Any | None:
        """One message (or None after `timeout` s), keeping our HEARTBEAT going."""
        self.heartbeat_if_due()
        timeout = max(0.0, min(timeout, HEARTBEAT_PERIOD_S))
        for _ in range(2):
            for c in self.links:
                msg = c.recv_msg()
                if msg is not None:
                    return msg
            try:
                select.select([c.fd for c in self.links], [], [], timeout)
            except (OSError, ValueError):
                time.sleep(timeout)
            timeout = 0.0
        return None

    def wait_companion(self, timeout: float, sink: Callable[[Any, float], None] | None = None,
                       compid: int = COMPANION_COMPID) -> int | None:
        """Wait for the companion's HEARTBEAT (or that of `compid`, e.g. the autopilot's
        for arm/disarm); return its sysid (the vehicle's S)."""
        deadline = self.clock() + timeout
        while (left := deadline - self.clock()) > 0:
            msg = self.recv(left)
            if msg is None:
                continue
            if sink is not None:
                sink(msg, self.clock())
            if (msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == compid
                    and self.target_sysid in (None, msg.get_srcSystem())):
                self.target_sysid = msg.get_srcSystem()
                return self.target_sysid
        return None

    def run_command(self, command: Command, timeout: float = 3.0,
                    sink: Callable[[Any, float], None] | None = None) -> Verdict:
        """Send `command` to the companion and wait for its COMMAND_ACK (and, on refusal,
        for the STATUSTEXT that gives the reason)."""
        if self.target_sysid is None:
            raise RuntimeError("no companion yet: call wait_companion first")
        self.send_command(command, self.target_sysid)
        tracker = AckTracker(command, self.target_sysid, self.sysid, self.clock(), timeout,
                             require_signed=self.signing)
        while (verdict := tracker.poll(self.clock())) is None:
            until = (tracker.deadline if tracker.result_at is None
                     else tracker.result_at + tracker.grace)
            left = until - self.clock()
            msg = self.recv(max(left, 0.0))
            if msg is not None:
                if sink is not None:
                    sink(msg, self.clock())
                tracker.feed(msg, self.clock())
        return verdict

    def run_upload(self, job: Any, sink: Callable[[Any, float], None] | None = None,
                   timeout_s: float = MISSION_TIMEOUT_S) -> Verdict:
        """Upload `job` (a job.JobFile) to the companion by the mission protocol and wait
        for its MISSION_ACK (and, on refusal, the STATUSTEXT that gives the reason)."""
        if self.target_sysid is None:
            raise RuntimeError("no companion yet: call wait_companion first")
        target = self.target_sysid
        tracker = UploadTracker(job, target, self.sysid, require_signed=self.signing,
                                timeout_s=timeout_s)
        send(self.conn.mav, target, tracker.start(self.clock()))
        while tracker.verdict is None:
            msg = self.recv(max(tracker.wake_at - self.clock(), 0.0))
            now = self.clock()
            if msg is not None:
                if sink is not None:
                    sink(msg, now)
                send(self.conn.mav, target, tracker.feed(msg, now))
            send(self.conn.mav, target, tracker.poll(now))
        return tracker.verdict
