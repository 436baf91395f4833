"""A minimal contract autopilot for node-shell tests (the SITL vehicle is the real peer in
tests/e2e; this one only needs to speak, so the node's MAVLink handling can be tested fast)."""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from bimppi_link.processes import free_udp_port

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from bimppi_link.protocol import AUTOPILOT_CONTRACT_VERSION

mavutil.set_dialect("ardupilotmega")


def wait_for(cond: Callable[[], Any], timeout: float = 5.0) -> Any:
    """Poll `cond` until it gives something truthy, and return that; fail after `timeout`
    wall seconds (a bound on how long a test may wait, never a figure it checks)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.01)
    raise AssertionError("condition not met in time")


class FakeAutopilot:
    """Sends HEARTBEAT and ATTITUDE to the node; records what the node sends back."""

    def __init__(self, node_port: int, sysid: int = 1, rate_hz: float = 100.0) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{node_port}",
                                               source_system=sysid, source_component=1)
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.sysid = sysid
        self.rate = rate_hz
        self.mode = 0
        self.armed = True
        self.roll = 0.0
        self.boot_ms = 1000
        self.received: list[Any] = []
        self.frames: list[Any] = []
        self.intervals: list[tuple[int, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.send_nan = False
        self.contract = AUTOPILOT_CONTRACT_VERSION  # echo controls[7]; 0 plays a v1/v2 autopilot
        self.script: list[float] = []  # rolls to send, one a sample, before `roll` again
        self.rollspeed = 0.0  # rad/s, ATTITUDE.rollspeed
        self.camera_answers = True  # the camera component (100) acks and captures
        self.images = 0  # images the camera took

    def start(self) -> FakeAutopilot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()

    def _run(self) -> None:
        next_hb = 0.0
        period = 1.0 / self.rate
        nxt = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                base = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | \
                    (mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                self.conn.mav.heartbeat_send(2, 3, base, self.mode, 4)
                # the echo goes out in every mode and carries the contract version
                self.conn.mav.actuator_control_target_send(0, 0, [0.0] * 7 + [self.contract])
            if now >= nxt:
                nxt += period
                self.boot_ms += int(period * 1000)
                roll = math.nan if self.send_nan else \
                    (self.script.pop(0) if self.script else self.roll)
                self.conn.mav.attitude_send(self.boot_ms, roll, 0.0, 0.0, self.rollspeed,
                                            0.0, 0.0)
                self.conn.mav.rc_channels_send(self.boot_ms, 8, 1500, 1500, 1900, 1500, 1000,
                                               *([0] * 13), 255)
            while (m := self.conn.recv_msg()) is not None:
                self._on(m)
            time.sleep(0.001)

    def _on(self, m: Any) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            return
        self.received.append(m)
        if t == "SET_ACTUATOR_CONTROL_TARGET":
            self.frames.append(m)
        elif t == "COMMAND_LONG" and m.target_component == 100:
            if self.camera_answers:
                self._as_camera(m)
        elif t == "COMMAND_LONG" and m.target_component == 1:
            if m.command == mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                self.intervals.append((int(m.param1), m.param2))
            elif m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
                self.mode = int(m.param2)
            self.conn.mav.command_ack_send(m.command, 0, 0, 0, m.get_srcSystem(),
                                           m.get_srcComponent())

    def _as_camera(self, m: Any) -> None:
        """The camera's COMMAND_ACK and CAMERA_IMAGE_CAPTURED, from component 100."""
        mav = self.conn.mav
        mav.srcComponent = 100
        try:
            mav.command_ack_send(m.command, 0, 0, 0, m.get_srcSystem(), m.get_srcComponent())
            mav.camera_image_captured_send(self.boot_ms, 0, 0, 0, 0, 0, 0, [1.0, 0, 0, 0],
                                           self.images, 1, b"")
            self.images += 1
        finally:
            mav.srcComponent = 1

    def of_type(self, name: str) -> list[Any]:
        return [m for m in list(self.received) if m.get_type() == name]


class Gcs:
    """A ground station on the node's GCS port."""

    def __init__(self, node_port: int, sysid: int = 255, key: bytes | None = None,
                 link_id: int | None = None, timestamp: int | None = None) -> None:
        self.node_port = node_port
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{node_port}",
                                               source_system=sysid, source_component=190)
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        if key is not None:
            # Accept what fails our key too, to see the node's (signed) refusal.
            self.conn.setup_signing(key, sign_outgoing=True,
                                    allow_unsigned_callback=lambda _mav, _id: True,
                                    link_id=link_id, initial_timestamp=timestamp)

    def command_frame(self, target: tuple[int, int], command: int, *params: float) -> bytes:
        """The bytes of a COMMAND_LONG as this GCS would send it (signed if it signs)."""
        p = list(params) + [0.0] * (7 - len(params))
        m = self.conn.mav.command_long_encode(target[0], target[1], command, 0, *p)
        return bytes(m.pack(self.conn.mav))

    def command(self, target: tuple[int, int], command: int, *params: float,
                timeout: float = 3.0) -> tuple[Any | None, list[str]]:
        return self.send_frame(self.command_frame(target, command, *params), command, timeout)

    def send_frame(self, frame: bytes, command: int, timeout: float = 3.0
                   ) -> tuple[Any | None, list[str]]:
        """Send raw bytes; wait for the COMMAND_ACK of `command` and the texts with it."""
        self.conn.write(frame)
        end = time.monotonic() + timeout
        ack, texts = None, []
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                if ack is not None:
                    break
                continue
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                ack = m
            elif m.get_type() == "STATUSTEXT":
                texts.append(m.text)
        return ack, texts

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)

    def close(self) -> None:
        self.conn.close()


@contextmanager
def node_beside_fakes(tmp: Path, vehicle: str, sysid: int = 7
                      ) -> Iterator[tuple[Any, Gcs]]:
    """A companion Node flying `vehicle` in a thread (logs in tmp/logs, ATTITUDE 100 Hz),
    a FakeAutopilot on its autopilot link and a Gcs on its GCS link: (settings, gcs).
    Everything is stopped on the way out."""
    from bimppi_link import config
    from bimppi_link.link import settings as companion_settings
    from bimppi_link.link.node import Node

    ap_port, gcs_port = free_udp_port(), free_udp_port()
    overrides: dict[str, object] = {"link.autopilot_url": f"udpin:127.0.0.1:{ap_port}",
                                    "link.gcs_url": f"udpin:127.0.0.1:{gcs_port}",
                                    "logs.dir": str(tmp / "logs"),
                                    "streams.attitude_hz": 100.0}
    settings = companion_settings.load(None, overrides)
    node = Node(settings, config.load(vehicle))
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    ap = FakeAutopilot(ap_port, sysid=sysid).start()
    gcs = Gcs(gcs_port)
    try:
        yield settings, gcs
    finally:
        gcs.close()
        node.stop()
        thread.join(5)
        ap.stop()
        node.close()
