"""Signing on the companion's GCS link: a forged frame changes nothing, a replay is refused
even after a restart, a shared key file is refused (issue 11, findings 1-3)."""

from __future__ import annotations

import json
import stat
import threading
from pathlib import Path

import pytest

from bimppi_link import config
from bimppi_link.keyfile import SigningKeyError
from bimppi_link.link import mav
from bimppi_link.link import settings as companion_settings
from bimppi_link.link.node import Node
from bimppi_link.link.signing import (
    BAD_SIGNATURE,
    OLD_TIMESTAMP,
    TIMESTAMP_MAX,
    SignatureChecker,
    StreamClock,
    TimestampStore,
    key_id,
    wall_timestamp,
)
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import COMPANION_COMPID, MAV_CMD_DO_SET_MODE

from .fakes import Gcs
from .test_node import KEY, Harness

TARGET = (7, COMPANION_COMPID)


def _accepted(gcs: Gcs, frame: bytes | None = None) -> tuple[bool, list[str]]:
    if frame is None:
        ack, texts = gcs.command(TARGET, MAV_CMD_DO_SET_MODE, 1, 0)
    else:
        ack, texts = gcs.send_frame(frame, MAV_CMD_DO_SET_MODE)
    assert ack is not None, "no COMMAND_ACK"
    return ack.result == 0, texts


# The forger's timestamp: the largest there is, or 10 s (in 10 us units) ahead of now.
# Named, not computed here: collection must not depend on the clock.
FORGED_AHEAD = {"at-the-limit": None, "ten-seconds-ahead": 10 * 100_000}


@pytest.mark.parametrize("forged", list(FORGED_AHEAD))
def test_a_forged_frame_does_not_lock_the_gcs_out(tmp_path: Path, forged: str) -> None:
    ahead = FORGED_AHEAD[forged]
    stamp = TIMESTAMP_MAX - 10 if ahead is None else wall_timestamp() + ahead
    h = Harness(tmp_path, signing=True)
    try:
        forger = Gcs(h.gcs_port, key=bytes(32), link_id=0, timestamp=stamp)
        ok, texts = _accepted(forger)
        assert not ok and any("bad signature" in t for t in texts)
        forger.close()
        for _ in range(2):  # the same GCS twice: a second, fresh `bimppi gcs` process
            good = Gcs(h.gcs_port, key=KEY, link_id=0)
            ok, texts = _accepted(good)
            assert ok, texts
            good.close()
    finally:
        h.close()


def test_a_replay_is_refused_before_and_after_a_restart(tmp_path: Path) -> None:
    h = Harness(tmp_path, signing=True)
    try:
        good = Gcs(h.gcs_port, key=KEY, link_id=0)
        frame = good.command_frame(TARGET, MAV_CMD_DO_SET_MODE, 1, 0)
        ok, texts = _accepted(good, frame)
        assert ok, texts
        ok, texts = _accepted(good, frame)  # the same bytes again (pymavlink refused it too)
        assert not ok
        good.close()
    finally:
        h.close()
    saved = json.loads((tmp_path / "logs" / "signing-timestamps.json").read_text())
    assert key_id(KEY) in saved["keys"] and KEY.hex() not in json.dumps(saved)
    h = Harness(tmp_path, signing=True)  # the companion restarted
    try:
        attacker = Gcs(h.gcs_port)
        ok, texts = _accepted(attacker, frame)
        assert not ok, "a command captured before the restart was obeyed after it"
        assert any("old timestamp" in t for t in texts), texts
        attacker.close()
        good = Gcs(h.gcs_port, key=KEY, link_id=0)  # the genuine GCS goes on
        ok, texts = _accepted(good)
        assert ok, texts
        good.close()
    finally:
        h.close()


def test_the_companion_refuses_a_key_others_can_read(tmp_path: Path) -> None:
    key = tmp_path / "key"
    key.write_bytes(KEY)
    key.chmod(0o644)
    with pytest.raises(SigningKeyError, match="chmod 600"):
        mav.load_signing_key(key)
    settings = companion_settings.load(None, {
        "link.autopilot_url": f"udpin:127.0.0.1:{free_udp_port()}",
        "logs.dir": str(tmp_path / "logs"),
        "link.signing_key_file": str(key)})
    with pytest.raises(ValueError, match="group/others"):
        Node(settings, config.load())
    key.chmod(0o600)
    assert mav.load_signing_key(key) == KEY


def test_signing_without_a_timestamp_file_is_refused() -> None:
    with pytest.raises(ValueError, match=r"link\.signing_timestamps_file"):
        companion_settings.load(None, {"link.autopilot_url": "udpin:127.0.0.1:14550",
                                       "link.signing_key_file": "/nonexistent"})


# --- the pure parts ----------------------------------------------------------------------
def _frames(key: bytes, timestamps: list[int], link_id: int = 0) -> list[bytearray]:
    sender = mav.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    sender.signing.secret_key = key
    sender.signing.sign_outgoing = True
    sender.signing.link_id = link_id
    out = []
    for ts in timestamps:
        sender.signing.timestamp = ts
        out.append(bytearray(sender.heartbeat_encode(6, 8, 0, 0, 0).pack(sender)))
    return out


def test_checker_hash_first_then_timestamps() -> None:
    now = wall_timestamp()
    checker = SignatureChecker(KEY)
    forged, = _frames(bytes(32), [TIMESTAMP_MAX])
    assert not checker.check(forged, 255, 190)
    assert checker.clock.streams == {} and checker.clock.timestamp < TIMESTAMP_MAX
    a, b = _frames(KEY, [now + 5, now + 6])
    assert checker.check(b, 255, 190)
    assert not checker.check(a, 255, 190)  # older than the stream's newest
    assert not checker.check(b, 255, 190)  # equal: a replay
    assert checker.refused[OLD_TIMESTAMP] == 2 and checker.refused[BAD_SIGNATURE] == 1
    stale, = _frames(KEY, [now - 61 * 100_000], link_id=3)
    assert not checker.check(stale, 255, 190)  # a new stream over a minute behind


def test_stream_clock_keeps_a_bounded_number_of_streams() -> None:
    clock = StreamClock()
    for i in range(1000):
        clock.accept((i % 256, i // 256, 1), i)
    assert len(clock.streams) <= 256 and clock.timestamp == 999


def test_store_is_atomic_owner_only_and_rate_limited(tmp_path: Path) -> None:
    t = [100.0]
    path = tmp_path / "stamps.json"
    store = TimestampStore(path, clock=lambda: t[0])
    clock = StreamClock(5, {(0, 255, 190): 5})
    store.update("k", clock, urgent=True)
    store.flush(force=True)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and store.writes == 1
    for i in range(100):  # a burst of commands: at most one write per MIN_WRITE_INTERVAL_S
        clock.accept((0, 255, 190), 10 + i)
        store.update("k", clock, urgent=True)
        store.flush()
    _wait(lambda: store.writes >= 1)
    assert store.writes == 1
    t[0] += 1.0
    store.flush()
    _wait(lambda: store.writes == 2)
    restored = TimestampStore(path).restore("k")
    assert restored.streams == {(0, 255, 190): 109}
    path.write_text("{not json")
    assert TimestampStore(path).restore("k").streams == {}  # reported, not fatal


def _wait(cond, timeout: float = 5.0) -> None:  # type: ignore[no-untyped-def]
    done = threading.Event()
    end = 0.0
    while not cond() and end < timeout:
        done.wait(0.01)
        end += 0.01
    assert cond()
