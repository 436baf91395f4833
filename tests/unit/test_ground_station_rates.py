"""The scripted ground station asks the autopilot for the ATTITUDE rate it reads (its
clock), as MAVProxy's `streamrate` does: once while the stream comes faster, again after a
restart brings the autopilot's default back, and not while the rate is right.
Real sockets: a fake autopilot's GCS port on loopback."""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link import harness
from bimppi_link.harness import AP_ATTITUDE_HZ, GroundStation
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ATTITUDE


class FakeAutopilot:
    """The autopilot's GCS port: learns the ground station from its heartbeat, sends it
    ATTITUDE, and keeps every COMMAND_LONG it got."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = mavlink2.MAVLink(None, 1, 1)
        self.peer: tuple[str, int] | None = None
        self.commands: list[mavlink2.MAVLink_command_long_message] = []
        self.parser = mavlink2.MAVLink(None)

    def read(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, self.peer = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_LONG":
                    self.commands.append(m)

    def until_requests(self, n: int, timeout: float = 10.0) -> list[tuple[float, float]]:
        """The rate requests once there are `n` (or at `timeout`: a loaded host's reader
        thread may be late)."""
        end = time.monotonic() + timeout
        while len(self.rate_requests()) < n and time.monotonic() < end:
            self.read(0.05)
        return self.rate_requests()

    def attitudes(self, boot_ms: list[int]) -> None:
        assert self.peer is not None, "no heartbeat from the ground station"
        for ms in boot_ms:
            self.sock.sendto(self.mav.attitude_encode(ms, 0, 0, 0, 0, 0, 0).pack(self.mav),
                             self.peer)
            time.sleep(0.002)

    def rate_requests(self) -> list[tuple[float, float]]:
        return [(m.param1, m.param2) for m in self.commands
                if m.command == MAV_CMD_SET_MESSAGE_INTERVAL]


def test_the_attitude_rate_is_asked_for_while_it_comes_faster(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(harness, "RATE_REQUEST_PAUSE_S", 0.5)
    ap = FakeAutopilot(free_udp_port())
    gs = GroundStation(free_udp_port(), ap.sock.getsockname()[1])
    wanted = (float(MSG_ATTITUDE), 1e6 / AP_ATTITUDE_HZ)
    try:
        end = time.monotonic() + 10.0
        while ap.peer is None and time.monotonic() < end:
            ap.read(0.1)  # the ground station's first heartbeat
        ap.attitudes(list(range(1000, 1100, 5)))  # the default: 200 Hz
        assert ap.until_requests(1) == [wanted]
        ap.attitudes(list(range(1115, 1500, 20)))  # now at the rate asked for
        ap.read(0.6)
        assert ap.rate_requests() == [wanted]  # once: neither a repeat nor a wrong ask
        ap.attitudes(list(range(0, 100, 5)))  # restarted: its clock and its default back
        assert ap.until_requests(2) == [wanted, wanted]
    finally:
        gs.close()
        ap.sock.close()
