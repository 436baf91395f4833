"""Several ground stations at once on the SITL vehicle (issue 12, item 4): every peer of a
udpin GCS port and every --out target gets every message; a command is answered to the
peer that sent it, and only to it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st
from sitl_rig import Rig

from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MSG_SERVO_OUTPUT_RAW,
    CopterMode,
)
from sitl.cli import gcs_urls, out_url
from sitl.server import MAX_PEERS, LinkError, UdpLink


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig(gcs_peers=2, outs=1)
    yield r
    r.close()


def test_every_ground_station_sees_the_heartbeat(rig: Rig) -> None:
    rig.settle(600)  # over a simulated second: the periodic heartbeat too
    for peer in [*rig.gcs, *rig.outs]:
        beats = [m for m in peer.of_type("HEARTBEAT") if m.get_srcComponent() == 1]
        assert len(beats) >= 2, peer.sock.getsockname()
        assert peer.of_type("ATTITUDE"), "telemetry goes to every peer"


def test_a_command_is_answered_to_its_sender_only(rig: Rig) -> None:
    a, b = rig.gcs
    a.send(a.mav.command_long_encode(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, MSG_SERVO_OUTPUT_RAW,
                                     0, 0, 0, 0, 0, 0))
    b.send(b.mav.command_long_encode(1, 1, MAV_CMD_DO_SET_MODE, 0,
                                     MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                     int(CopterMode.ALT_HOLD), 0, 0, 0, 0, 0))
    rig.settle()
    acks_a = a.of_type("COMMAND_ACK")
    acks_b = b.of_type("COMMAND_ACK")
    assert [(m.command, m.result, m.target_system) for m in acks_a] == \
        [(MAV_CMD_REQUEST_MESSAGE, MAV_RESULT_ACCEPTED, 255)]
    assert [(m.command, m.result, m.target_system) for m in acks_b] == \
        [(MAV_CMD_DO_SET_MODE, MAV_RESULT_ACCEPTED, 254)]
    assert not rig.outs[0].of_type("COMMAND_ACK")
    # the mode change itself is news for everyone
    for peer in [*rig.gcs, *rig.outs]:
        assert peer.of_type("HEARTBEAT")[-1].custom_mode == CopterMode.ALT_HOLD


def test_peers_beyond_the_limit_replace_the_least_recent() -> None:
    r = Rig(gcs_peers=MAX_PEERS + 1)
    try:
        link = r.links[1]
        assert len(link.peers) == MAX_PEERS
        first_port = r.gcs[0].sock.getsockname()[1]
        assert all(port != first_port for _host, port in link.peers)
    finally:
        r.close()


def test_gcs_and_out_options() -> None:
    assert out_url("127.0.0.1:14552") == "udpout:127.0.0.1:14552"
    assert out_url("udp:10.0.0.2:14550") == "udpout:10.0.0.2:14550"
    with pytest.raises(LinkError, match="HOST:PORT"):
        out_url("14552")
    assert [n for n, _u, _p in gcs_urls(None, ["a:1", "b:2"])] == ["gcs", "out1", "out2"]
    assert gcs_urls(["none"], []) == []
    names = [n for n, _u, _p in gcs_urls(["udpin:127.0.0.1:1", "udpin:127.0.0.1:2"], [])]
    assert names == ["gcs", "gcs2"]


@given(st.lists(st.integers(1, 12), max_size=60), st.integers(1, 4))
def test_peers_are_the_most_recently_heard(ports: list[int], max_peers: int) -> None:
    link = UdpLink("gcs", f"udpin:127.0.0.1:{free_udp_port()}", 1, 2000, max_peers)
    try:
        for p in ports:
            link.learn(("127.0.0.1", p))
        recent: list[int] = []
        for p in reversed(ports):  # distinct, newest first
            if p not in recent:
                recent.append(p)
        assert [p for _h, p in link.peers] == list(reversed(recent[:max_peers]))
        assert link.peer == (("127.0.0.1", ports[-1]) if ports else None)
    finally:
        link.close()
