"""The SITL server under hostile input, in-process on loopback and stepped by the test (no
wall-clock timing): refusal texts are rate-limited and long texts chunked (issue 11,
finding 5)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from sitl_rig import Peer

from bimppi_link.gcs.commands import TextAssembler
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import MAV_CMD_DO_SET_MODE, TEXT_DROPPED_FORMAT
from bimppi_link.texts import KIND_BURST, KIND_PER_S
from sitl import config as sim_config
from sitl.server import Server, UdpLink
from sitl.sim import SimVehicle


class Rig:
    def __init__(self) -> None:
        self.vehicle = SimVehicle(sim_config.from_mapping({}), 0)
        self.links = [UdpLink(name, f"udpin:127.0.0.1:{free_udp_port()}", 1,
                              self.vehicle.tick_us) for name in ("companion", "gcs")]
        self.server = Server(self.vehicle, self.links, log=lambda s: None)
        ports = [link.sock.getsockname()[1] for link in self.links]
        self.companion, self.gcs = Peer(ports[0], 1), Peer(ports[1], 255)
        for peer in (self.companion, self.gcs):  # both links learn their peer
            peer.send(peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
        self.pump(10)

    def pump(self, ticks: int) -> None:
        """Serve `ticks` simulated loop ticks, reading whatever arrived first."""
        for _ in range(ticks):
            self.server.poll(0.0)
            self.server.step()

    def settle(self) -> None:
        """Read until the sockets are empty (waits on the socket, never on a clock)."""
        for _ in range(200):
            self.server.poll(0.005)
            self.server.step()

    def close(self) -> None:
        self.server.close()
        self.companion.close()
        self.gcs.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def _texts(msgs: list[Any]) -> list[Any]:
    return [m for m in msgs if m.get_type() == "STATUSTEXT"]


def _starts(msgs: list[Any]) -> int:
    """Texts, not chunks."""
    return sum(1 for m in _texts(msgs) if m.chunk_seq == 0)


def test_a_command_flood_gets_few_texts_on_every_link(rig: Rig) -> None:
    rig.companion.received(), rig.gcs.received()
    t0 = rig.vehicle.t_us
    for _ in range(300):  # DO_SET_MODE without CUSTOM_MODE_ENABLED: refused with a text
        rig.gcs.send(rig.gcs.mav.command_long_encode(1, 1, MAV_CMD_DO_SET_MODE, 0,
                                                     0, 4, 0, 0, 0, 0, 0))
    rig.settle()
    sim_s = (rig.vehicle.t_us - t0) / 1e6
    gcs = rig.gcs.received()
    acks = [m for m in gcs if m.get_type() == "COMMAND_ACK"]
    assert len(acks) >= 150  # every command still answered (UDP may drop a few)
    limit = KIND_BURST + KIND_PER_S * sim_s + 1
    assert _starts(gcs) <= limit
    assert _starts(rig.companion.received()) <= limit


def test_a_long_text_is_sent_whole_in_chunks(rig: Rig) -> None:
    rig.companion.received()
    text = TEXT_DROPPED_FORMAT.format(324, 104, 101, 102, 103)  # was cut at 50 characters
    assert len(text) > 50
    rig.server.statustext(4, text)
    rig.settle()
    asm = TextAssembler()
    whole = [asm.push_msg(m) for m in _texts(rig.companion.received())]
    assert text in whole


def test_every_datagram_is_accounted_for_by_reason(rig: Rig) -> None:
    """Finding 6: truncated frames and unknown ids were not counted in MAV_BAD."""
    counters = rig.vehicle.autopilot.stream.counters
    before = counters.garbage
    good = rig.gcs.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(rig.gcs.mav)
    unknown = bytearray(good)
    unknown[7], unknown[8] = 0xAB, 0xCD  # msgid 52651: no such message
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    inputs = {"truncated": good[:-3], "unknown_id": bytes(unknown), "crc": bytes(bad_crc),
              "junk": b"\x00\x01\x02hello"}
    for data in inputs.values():
        rig.gcs.send_raw(data)
    rig.gcs.send_raw(good)
    rig.settle()
    assert counters.garbage - before == len(inputs)  # MAV_BAD, one per bad datagram
    counts = rig.server.input_counts()
    for reason in inputs:
        assert counts.dropped[reason] >= 1, (reason, counts.describe())
    assert counts.unaccounted == 0 and counts.decoded >= 3
    rig.gcs.received()
    rig.pump(round(1.5e6 / rig.vehicle.tick_us))  # the counters go out once a second
    values = {m.name: m.value for m in rig.gcs.received() if m.get_type() == "NAMED_VALUE_INT"}
    assert values.get("MAV_DTRN", 0) >= 1 and values.get("MAV_DUNK", 0) >= 1
