"""The SITL vehicle's camera component over real loopback UDP: MAV_CMD_IMAGE_START_CAPTURE
gets COMMAND_ACK and CAMERA_IMAGE_CAPTURED from component 100 with the true attitude, and
every capture is recorded with the true roll about the pipe. The server is stepped by the
test (no wall-clock timing)."""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Iterator
from typing import Any

import pytest

from bimppi_link.processes import free_udp_port

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link.protocol import (
    AUTOPILOT_COMPID,
    CAMERA_COMPID,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
)
from sitl import config as sim_config
from sitl.physics import ardupilot_euler
from sitl.server import Server, UdpLink
from sitl.sim import SimVehicle, StartState


class Peer:
    """A loopback socket speaking MAVLink 2 to one of the server's links."""

    def __init__(self, port: int, sysid: int, compid: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, sysid, compid)

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def capture(self, sequence: float, images: float = 1.0, command: int =
                MAV_CMD_IMAGE_START_CAPTURE, target: int = CAMERA_COMPID) -> None:
        self.send(self.mav.command_long_encode(1, target, command, 0, 0.0, 0.0, images,
                                               sequence, 0.0, 0.0, 0.0))

    def drain(self) -> list[Any]:
        out: list[Any] = []
        self.sock.setblocking(False)
        try:
            while True:
                try:
                    data = self.sock.recv(65535)
                except BlockingIOError:
                    return out
                out.extend(m for m in self.mav.parse_buffer(data) or []
                           if m.get_type() in ("COMMAND_ACK", "CAMERA_IMAGE_CAPTURED"))
        finally:
            self.sock.settimeout(2.0)

    def answers(self, server: Server, count: int) -> list[Any]:
        """Serve the server until `count` answers arrived (waits on the socket only)."""
        got: list[Any] = []
        for _ in range(200):
            server.poll(0.01)
            got.extend(self.drain())
            if len(got) >= count:
                break
        return got


class Rig:
    def __init__(self, phi_deg: float = 40.0) -> None:
        self.vehicle = SimVehicle(sim_config.from_mapping({}), 0, StartState(phi_deg=phi_deg))
        self.links = [UdpLink(name, f"udpin:127.0.0.1:{free_udp_port()}", 1,
                              self.vehicle.tick_us) for name in ("companion", "gcs")]
        self.server = Server(self.vehicle, self.links, log=lambda s: None)
        ports = [link.sock.getsockname()[1] for link in self.links]
        self.companion, self.gcs = Peer(ports[0], 1, 191), Peer(ports[1], 255, 190)

    def close(self) -> None:
        self.server.close()
        self.companion.sock.close()
        self.gcs.sock.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def test_a_capture_is_acknowledged_reported_and_recorded_with_the_true_roll(rig: Rig) -> None:
    for _ in range(20):
        rig.server.step()
    rig.companion.capture(1)
    ack, image = rig.companion.answers(rig.server, 2)
    phys = rig.vehicle.physics  # no step since the command: the state it was taken in
    assert ack.get_type() == "COMMAND_ACK" and ack.command == MAV_CMD_IMAGE_START_CAPTURE
    assert ack.result == MAV_RESULT_ACCEPTED
    assert (ack.get_srcComponent(), ack.target_system, ack.target_component) == \
        (CAMERA_COMPID, 1, 191)
    assert image.get_type() == "CAMERA_IMAGE_CAPTURED"
    assert image.get_srcComponent() == CAMERA_COMPID
    assert (image.image_index, image.capture_result) == (0, 1)
    assert image.time_boot_ms == phys.t_us // 1000
    assert image.file_url.rstrip("\0") == "sitl://camera/img0000.jpg"
    # q is the true attitude in ArduPilot's NED/FRD: its roll is the vehicle's roll
    w, x, y, z = image.q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    assert roll == pytest.approx(ardupilot_euler(phys.q)[0], abs=1e-6)
    [capture] = rig.server.camera.captures
    assert capture.phi_rad == phys.roll_unwrapped
    assert capture.requester == (1, 191)
    assert math.degrees(capture.phi_rad) == pytest.approx(40.0, abs=2.0)


def test_a_retransmitted_command_is_not_taken_twice(rig: Rig) -> None:
    rig.companion.capture(7)
    first = rig.companion.answers(rig.server, 2)
    for _ in range(50):
        rig.server.step()
    rig.companion.capture(7)  # the ACK was lost, say: the same sequence again
    again = rig.companion.answers(rig.server, 2)
    assert [m.result for m in again if m.get_type() == "COMMAND_ACK"] == [MAV_RESULT_ACCEPTED]
    assert [m.image_index for m in again if m.get_type() == "CAMERA_IMAGE_CAPTURED"] == [0]
    assert first[1].time_boot_ms == again[1].time_boot_ms
    rig.companion.capture(8)
    new = rig.companion.answers(rig.server, 2)
    assert new[1].image_index == 1
    assert [c.sequence for c in rig.server.camera.captures] == [7, 8]


def test_what_the_camera_cannot_do_is_refused_and_the_autopilot_stays_out(rig: Rig) -> None:
    rig.gcs.capture(1, images=0)  # capture until stopped: not simulated
    rig.gcs.capture(2, images=math.nan)
    rig.gcs.capture(3, command=2001)  # MAV_CMD_IMAGE_STOP_CAPTURE
    acks = rig.gcs.answers(rig.server, 3)
    assert [(m.get_srcComponent(), m.result) for m in acks] == [
        (CAMERA_COMPID, MAV_RESULT_UNSUPPORTED), (CAMERA_COMPID, MAV_RESULT_DENIED),
        (CAMERA_COMPID, MAV_RESULT_UNSUPPORTED)]
    assert rig.server.camera.captures == []
    # a capture sent to the autopilot is the autopilot's: it does not know the command
    rig.gcs.capture(4, target=AUTOPILOT_COMPID)
    [ack] = rig.gcs.answers(rig.server, 1)
    assert (ack.get_srcComponent(), ack.result) == (AUTOPILOT_COMPID, MAV_RESULT_UNSUPPORTED)
    assert rig.server.camera.captures == []


def test_each_link_is_answered_on_itself_and_the_images_count_on(rig: Rig) -> None:
    rig.gcs.capture(1)
    gcs_answers = rig.gcs.answers(rig.server, 2)
    rig.companion.capture(1)  # another requester: its own sequence numbers
    companion_answers = rig.companion.answers(rig.server, 2)
    assert gcs_answers[1].image_index == 0 and companion_answers[1].image_index == 1
    assert gcs_answers[0].target_component == 190
    assert companion_answers[0].target_component == 191
    assert rig.gcs.drain() == []


def test_the_log_line_of_a_capture_is_read_back() -> None:
    from sitl.camera import captures_in_log

    lines: list[str] = []
    r = Rig()
    r.server.camera.log = lines.append
    try:
        r.companion.capture(5)
        r.companion.answers(r.server, 2)
    finally:
        r.close()
    assert captures_in_log("\n".join(["noise", *lines])) == \
        {5: pytest.approx(math.degrees(r.server.camera.captures[0].phi_rad), abs=0.01)}
