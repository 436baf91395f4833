"""The node shell over real loopback sockets, against a minimal fake autopilot."""

from __future__ import annotations

import itertools
import math
import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bimppi_link import config
from bimppi_link.link import settings as companion_settings
from bimppi_link.link.logs import SAMPLE_HEADER
from bimppi_link.link.node import Node
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import COMPANION_COMPID, MAV_CMD_DO_SET_MODE, MAV_CMD_PLAN_START

from .fakes import FakeAutopilot, Gcs, wait_for

KEY = bytes(range(32))


class Harness:
    def __init__(self, tmp: Path, sysid: int = 7, signing: bool = False,
                 heartbeat_timeout_s: float = 3.0, extra: dict[str, object] | None = None,
                 settings_file: Path | None = None, vehicle: str | None = None) -> None:
        self.ap_port, self.gcs_port = free_udp_port(), free_udp_port()
        overrides: dict[str, object] = {
            "link.autopilot_url": f"udpin:127.0.0.1:{self.ap_port}",
            "link.gcs_url": f"udpin:127.0.0.1:{self.gcs_port}",
            "logs.dir": str(tmp / "logs"),
            "streams.attitude_hz": 100.0,
            "link.heartbeat_timeout_s": heartbeat_timeout_s,
            **(extra or {}),
        }
        if signing:
            keyfile = tmp / "key"
            keyfile.write_bytes(KEY)
            keyfile.chmod(0o600)
            overrides["link.signing_key_file"] = str(keyfile)
        self.node = Node(companion_settings.load(settings_file, overrides),
                         config.load(vehicle))
        self.thread = threading.Thread(target=self.node.run, daemon=True)
        self.thread.start()
        self.ap = FakeAutopilot(self.ap_port, sysid=sysid).start()
        self.sysid = sysid
        wait_for(lambda: self.node.sysid == sysid)

    def wait_static(self, seconds: float = 0.7) -> None:
        """Until the node has seen `seconds` more of the (static) fake autopilot's samples.
        The static guard counts autopilot time, which a loaded host slows: a wall-clock
        sleep could send the command before the guard is satisfied."""
        start = self.ap.boot_ms / 1000.0
        wait_for(lambda: self.node.tel.t >= start + seconds, timeout=30.0)

    def close(self) -> None:
        self.node.stop()
        self.thread.join(5)
        self.ap.stop()
        self.node.close()


@pytest.fixture
def harness(tmp_path: Path) -> Iterator[Harness]:
    h = Harness(tmp_path)
    yield h
    h.close()


def test_identity_and_stream_requests(harness: Harness) -> None:
    wait_for(lambda: harness.ap.of_type("HEARTBEAT"))
    hb = harness.ap.of_type("HEARTBEAT")[-1]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (7, COMPANION_COMPID)
    assert hb.type == 18 and hb.custom_mode == 0  # ONBOARD_CONTROLLER, regime N
    wait_for(lambda: {i for i, _ in harness.ap.intervals} >= {30, 65, 36})
    rates = dict(harness.ap.intervals)
    assert 140 not in rates  # the echo goes with SERVO_OUTPUT_RAW; ArduCopter DENIES 140
    assert rates[30] == pytest.approx(1e4)  # 100 Hz
    assert hb.get_header().incompat_flags is not None
    assert harness.ap.conn.mavlink20()


def test_commands_obeyed_only_from_the_gcs_sysid(harness: Harness) -> None:
    gcs = Gcs(harness.gcs_port, sysid=42)
    ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 2)
    assert ack is not None and ack.result == 2  # DENIED
    assert any("sysid" in t for t in texts)
    gcs.close()
    gcs = Gcs(harness.gcs_port)
    ack, _ = gcs.command((7, 1), MAV_CMD_DO_SET_MODE, 1, 2, timeout=0.5)
    assert ack is None  # not addressed to us: not ours to answer
    ack, _ = gcs.command((9, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 2, timeout=0.5)
    assert ack is None
    ack, texts = gcs.command((7, COMPANION_COMPID), 31999)
    assert ack is not None and ack.result == 3 and any("unsupported" in t for t in texts)
    ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_PLAN_START, 0, 6, 1)
    assert ack is not None and ack.result == 2 and any("state" in t for t in texts)
    gcs.close()


def test_entry_streams_valid_frames(harness: Harness) -> None:
    gcs = Gcs(harness.gcs_port)
    harness.wait_static()
    harness.ap.roll = 0.05
    ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 2)
    assert ack is not None and ack.result == 0, texts
    wait_for(lambda: harness.ap.mode == 51)
    wait_for(lambda: len(harness.ap.frames) > 50)
    frames = list(harness.ap.frames)
    times = [f.time_usec for f in frames]
    assert all(b > a for a, b in itertools.pairwise(times))
    for f in frames:
        assert (f.target_system, f.target_component, f.group_mlx) == (7, 1, 3)
        assert all(-1.0 <= c <= 1.0 for c in f.controls[:4])
        assert f.controls[7] == 0.0
    assert frames[-1].controls[5] == pytest.approx(0.05, abs=1e-6)
    # Non-finite attitude: no frames for it.
    harness.ap.send_nan = True
    time.sleep(0.2)
    n = len(harness.ap.frames)
    time.sleep(0.2)
    assert len(harness.ap.frames) == n
    harness.ap.send_nan = False
    wait_for(lambda: len(harness.ap.frames) > n + 10)
    gcs.close()
    harness.node.logs.flush()
    logs = list((Path(harness.node.settings.logs.dir)).glob("samples-*.csv"))
    assert logs and logs[0].read_text().splitlines()[0] == SAMPLE_HEADER


def test_glitched_attitude_never_moves_the_turn(harness: Harness) -> None:
    # The finding: roll 0 -> 2.0 -> -2.2 -> 0 rad left the frames carrying phi = 2 pi
    # and saturated outputs while the vehicle was level.
    gcs = Gcs(harness.gcs_port)
    harness.wait_static()
    ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 2)
    assert ack is not None and ack.result == 0, texts
    wait_for(lambda: len(harness.ap.frames) > 20)
    harness.ap.script = [2.0, -2.2]
    wait_for(lambda: not harness.ap.script)
    n = len(harness.ap.frames)
    wait_for(lambda: len(harness.ap.frames) > n + 20)
    assert all(abs(f.controls[5]) < 0.01 for f in list(harness.ap.frames))
    assert abs(harness.node.tel.phi) < 0.01
    assert harness.node.stats.glitches >= 2
    gcs.close()


def test_garbage_does_not_stop_the_node(harness: Harness) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk = [os.urandom(n) for n in (1, 7, 40, 280, 600)] + [b"\xfd" * 300, b"\xfe\x09" * 100]
    for _ in range(50):
        for j in junk:
            s.sendto(j, ("127.0.0.1", harness.gcs_port))
            s.sendto(j, ("127.0.0.1", harness.ap_port))
    s.close()
    gcs = Gcs(harness.gcs_port)
    for _ in range(3):  # a GCS retries a command (the flood may have overrun the socket)
        ack, _ = gcs.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 0, timeout=1.0)
        if ack is not None:
            break
    assert ack is not None and ack.result == 0
    gcs.close()
    assert harness.thread.is_alive()
    assert harness.node.stats.garbage > 0
    assert len(harness.node.gcs.peers) == 1  # junk senders never became peers


def test_reboot_re_requests_streams(harness: Harness) -> None:
    wait_for(lambda: len(harness.ap.intervals) >= 4)
    n = len(harness.ap.intervals)
    harness.ap.boot_ms = 10  # the autopilot restarted
    wait_for(lambda: len(harness.ap.intervals) >= n + 4)


def test_an_autopilot_reboot_restarts_the_turn_count(tmp_path: Path) -> None:
    # The finding: after a plan past 360 deg the autopilot rebooted (the link was lost
    # meanwhile) and the companion kept the old turn count: 476 deg for a true 115.6 deg.
    h = Harness(tmp_path, heartbeat_timeout_s=0.5)
    try:
        step = 0.02  # rad a sample at 100 Hz: 2 rad/s
        h.ap.rollspeed = step * h.ap.rate
        h.ap.script = [math.remainder(k * step, 2 * math.pi) for k in range(1, 401)]
        wait_for(lambda: not h.ap.script)
        h.ap.rollspeed = 0.0
        h.ap.roll = math.remainder(8.0, 2 * math.pi)  # where the script ended
        wait_for(lambda: abs(h.node.tel.phi - 8.0) < 0.05)  # past one whole turn
        h.ap.stop()  # the autopilot goes away ...
        wait_for(lambda: not h.node.watch.up)
        h.ap = FakeAutopilot(h.ap_port, sysid=7)  # ... and boots again: time from zero
        h.ap.boot_ms, h.ap.roll = 0, 0.3
        h.ap.start()
        wait_for(lambda: h.node.watch.up and h.node.tel.phi != 8.0)
        wait_for(lambda: abs(h.node.tel.phi - 0.3) < 1e-3)  # turn 0, not 0.3 + 2 pi
    finally:
        h.close()


def test_signing(tmp_path: Path) -> None:
    h = Harness(tmp_path, signing=True)
    try:
        unsigned = Gcs(h.gcs_port)
        ack, texts = unsigned.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 0)
        assert ack is not None and ack.result == 2 and any("unsigned" in t for t in texts)
        unsigned.close()
        wrong = Gcs(h.gcs_port, key=bytes(32))
        ack, texts = wrong.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 0)
        assert ack is not None and ack.result == 2 and any("bad signature" in t for t in texts)
        wrong.close()
        good = Gcs(h.gcs_port, key=KEY)
        ack, texts = good.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 0)
        assert ack is not None and ack.result == 0, texts
        good.close()
    finally:
        h.close()


def test_sample_age_and_compute_reported(harness: Harness) -> None:
    gcs = Gcs(harness.gcs_port)
    gcs.heartbeat()
    end = time.monotonic() + 3
    names = set()
    while time.monotonic() < end and not {"LNK_RATE", "LNK_AGE", "LNK_CMP", "LNK_MISS"} <= names:
        m = gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.2)
        if m is not None:
            names.add(m.name)
            assert math.isfinite(m.value)
    assert {"LNK_RATE", "LNK_AGE", "LNK_CMP", "LNK_MISS"} <= names
    gcs.close()


def test_entry_is_refused_with_a_v2_autopilot(harness: Harness) -> None:
    harness.ap.contract = 0  # a v1/v2 firmware leaves the echo's controls[7] at 0
    harness.wait_static()  # an echo heard, static for the guard
    gcs = Gcs(harness.gcs_port)
    ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 2)
    assert ack is not None and ack.result == 2, texts  # DENIED
    said = "".join(texts)  # a long reason comes in 50-character STATUSTEXT chunks
    assert "contract" in said and "v0" in said and "needs v3" in said, texts
    assert harness.ap.mode != 51
    gcs.close()


def test_the_ground_station_gets_every_companion_value(harness: Harness) -> None:
    from bimppi_link.protocol import COMPANION_VALUE_PREFIX, CompanionValue

    live = {CompanionValue.REF, CompanionValue.PHI, CompanionValue.TAU}  # only while streaming
    gcs = Gcs(harness.gcs_port)
    gcs.heartbeat()
    seen: set[str] = set()
    end = time.monotonic() + 4.0
    while time.monotonic() < end and not set(CompanionValue) - live <= seen:
        m = gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.1)
        if m is not None:
            seen.add(m.name)
    gcs.close()
    assert set(CompanionValue) - live <= seen
    assert all(n.startswith(COMPANION_VALUE_PREFIX) and len(n) <= 10 for n in seen)


def test_a_restarted_node_with_a_configured_sysid_resumes_the_saved_plan(
        tmp_path: Path) -> None:
    # The resume check compares the saved sysid with the node's: a configured sysid (never
    # learned from a HEARTBEAT) must count as the node's too.
    import json

    from bimppi_link.modes import State
    from bimppi_link.plans import make_plan

    plan = make_plan(0, 6, 1, 0.0, 20, math.radians(15))
    state = tmp_path / "state.json"
    state.write_text(json.dumps({"sysid": 7, "boot_ms": 500, "phi": 0.0, "wall": time.time(),
                                 "streaming": True, "plan": {
                                     "kind": int(plan.kind), "rate": plan.rate,
                                     "direction": plan.direction, "end": plan.end}}))
    h = Harness(tmp_path, extra={"link.sysid": 7, "state_file": str(state)})
    try:
        h.ap.mode = 51  # found in INSPECT, armed: the autopilot HOLDs, we take over
        wait_for(lambda: h.node.machine.state is State.PLAN)
        assert h.node.machine.plan == plan
        wait_for(lambda: len(h.ap.frames) > 10)
    finally:
        h.close()
