"""An in-process SITL server on loopback with raw MAVLink peers, stepped by the test (no
wall-clock timing): a plain module, as sitl_helpers."""

from __future__ import annotations

import os
import socket
from typing import Any

from bimppi_link.processes import free_udp_port

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import config as sim_config
from sitl.server import MAX_PEERS, Server, UdpLink
from sitl.sim import SimVehicle


class Peer:
    """A raw loopback socket speaking MAVLink 2; `port` None: it only listens."""

    def __init__(self, port: int | None, sysid: int, compid: int = 190,
                 listen_port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", listen_port))
        self.sock.setblocking(False)
        self.addr = ("127.0.0.1", port) if port is not None else None
        self.mav = mavlink2.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        self.seen: list[Any] = []

    def send(self, msg: Any) -> None:
        assert self.addr is not None
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def send_raw(self, data: bytes) -> None:
        assert self.addr is not None
        self.sock.sendto(data, self.addr)

    def received(self) -> list[Any]:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            out.extend(m for m in self.mav.parse_buffer(data) or []
                       if m.get_type() != "BAD_DATA")
        self.seen.extend(out)
        return out

    def of_type(self, kind: str) -> list[Any]:
        self.received()
        return [m for m in self.seen if m.get_type() == kind]

    def close(self) -> None:
        self.sock.close()


class Rig:
    """The vehicle behind a companion link and one udpin GCS link (several peers), plus
    `outs` udpout links to listening peers."""

    def __init__(self, gcs_peers: int = 2, outs: int = 0) -> None:
        self.vehicle = SimVehicle(sim_config.from_mapping({}), 0)
        tick = self.vehicle.tick_us
        self.links = [UdpLink("companion", f"udpin:127.0.0.1:{free_udp_port()}", 1, tick),
                      UdpLink("gcs", f"udpin:127.0.0.1:{free_udp_port()}", 1, tick, MAX_PEERS)]
        self.outs = [Peer(None, 255) for _ in range(outs)]
        for i, out in enumerate(self.outs):
            port = out.sock.getsockname()[1]
            self.links.append(UdpLink(f"out{i + 1}", f"udpout:127.0.0.1:{port}", 1, tick,
                                      MAX_PEERS))
        self.server = Server(self.vehicle, self.links, log=lambda s: None)
        gcs_port = self.links[1].sock.getsockname()[1]
        self.gcs = [Peer(gcs_port, 255 - i) for i in range(gcs_peers)]
        for peer in self.gcs:  # the link learns each peer from its first packet
            peer.send(peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
        self.settle()

    def settle(self, rounds: int = 100) -> None:
        """Serve what arrived and step the vehicle (waits on the socket, not on a clock)."""
        for _ in range(rounds):
            self.server.poll(0.002)
            self.server.step()

    def close(self) -> None:
        self.server.close()
        for peer in [*self.gcs, *self.outs]:
            peer.close()
