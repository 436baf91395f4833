"""Every datagram into the companion and into the ground station is counted by outcome, and
the counts are in their status output (issue 11, accounting)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

from bimppi_link.accounting import REASONS
from bimppi_link.gcs.connection import GcsConnection
from bimppi_link.gcs.status import StatusModel, format_status
from bimppi_link.link.mav import mavlink
from bimppi_link.processes import free_udp_port

from .fakes import Gcs, wait_for
from .test_node import Harness


def bad_datagrams() -> tuple[dict[str, bytes], bytes]:
    mav = mavlink.MAVLink(None, 255, 190)
    good = bytes(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
    unknown = bytearray(good)
    unknown[7], unknown[8] = 0xAB, 0xCD  # msgid 52651: no such message
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    return {"truncated": good[:-3], "unknown_id": bytes(unknown), "crc": bytes(bad_crc),
            "junk": b"\x00\x01\x02hello"}, good


def test_the_companion_counts_every_datagram_by_reason(tmp_path: Path) -> None:
    h = Harness(tmp_path)
    gcs = Gcs(h.gcs_port)
    try:
        bad, good = bad_datagrams()
        for data in bad.values():
            gcs.conn.write(data)
        gcs.conn.write(good)
        counts = h.node.gcs.inputs
        wait_for(lambda: all(counts.dropped[r] >= 1 for r in bad) and counts.decoded >= 1)
        assert counts.unaccounted == 0
        names = {f"LNK_D{REASONS[r]}" for r in bad}
        seen: dict[str, float] = {}
        end = time.monotonic() + 5
        # a report whose figures were taken before the counts moved may still be going out
        while time.monotonic() < end and not all(seen.get(n, 0) >= 1 for n in names):
            m = gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.2)
            if m is not None:
                seen[m.name] = m.value
        assert all(seen.get(n, 0) >= 1 for n in names), seen
    finally:
        gcs.close()
        h.close()


def test_the_ground_station_counts_every_datagram_by_reason() -> None:
    port = free_udp_port()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", port))
    peer.settimeout(5.0)
    conn = GcsConnection(f"udpout:127.0.0.1:{port}")
    try:
        conn.heartbeat_if_due()
        _, gcs_addr = peer.recvfrom(65535)  # where the ground station listens
        bad, good = bad_datagrams()
        for data in bad.values():
            peer.sendto(data, gcs_addr)
        peer.sendto(good, gcs_addr)
        end = time.monotonic() + 5
        while time.monotonic() < end and conn.input_counts().datagrams < len(bad) + 1:
            conn.recv(0.1)
        counts = conn.input_counts()
        assert {r: counts.dropped[r] for r in bad} == dict.fromkeys(bad, 1), counts.describe()
        assert counts.decoded == 1 and counts.unaccounted == 0
        model = StatusModel()
        model.status.gcs_inputs = counts
        line = next(x for x in format_status(model, 0.0) if x.startswith("dropped input"))
        assert "ground station 4 (crc 1, truncated 1, unknown_id 1, junk 1)" in line
    finally:
        conn.close()
        peer.close()
