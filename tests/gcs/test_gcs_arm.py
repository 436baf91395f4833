"""`bimppi gcs arm` / `disarm` against the SITL vehicle over loopback (issue 12, item 6),
with a second, raw ground station on the same SITL port at the same time (item 4): both
see the vehicle, each gets its own COMMAND_ACKs; a plain disarm in flight is refused by the
autopilot (with the reason and the way to force it), `--force` disarms."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink import mavutil

from bimppi_link.cli import main
from bimppi_link.gcs.commands import (
    ArgumentError,
    ExitCode,
    arm_command,
    command_from_words,
    disarm_command,
)
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    ARM_DISARM_FORCE,
    AUTOPILOT_COMPID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MSG_HEARTBEAT,
)

from .mavproxy_run import REPO


class RawGcs:
    """A second ground station: plain pymavlink, sysid 200, reading in a thread."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=200,
                                               source_component=190)
        self.seen: list[Any] = []
        self.lock = threading.Lock()
        self.stop = False
        self.throttle = 0  # RC3 override while > 0 (kept alive)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self.stop:
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                if self.throttle:
                    self.conn.mav.rc_channels_override_send(
                        1, 1, 1500, 1500, self.throttle, 1500, 0, 0, 0, 0)
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                with self.lock:
                    self.seen.append(msg)

    def of_type(self, kind: str) -> list[Any]:
        with self.lock:
            return [m for m in self.seen if m.get_type() == kind]

    def wait(self, cond: Any, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(0.05)
        return False

    def armed(self) -> bool | None:
        beats = [m for m in self.of_type("HEARTBEAT") if m.get_srcComponent() == AUTOPILOT_COMPID]
        return bool(beats[-1].base_mode & MAV_MODE_FLAG_SAFETY_ARMED) if beats else None

    def close(self) -> None:
        self.stop = True
        self.thread.join(2)
        self.conn.close()


@pytest.fixture
def sitl() -> Iterator[int]:
    gcs, companion = free_udp_port(), free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "--companion",
                             f"udpin:127.0.0.1:{companion}", "--gcs",
                             f"udpin:127.0.0.1:{gcs}", "--quiet"], cwd=REPO)
    try:
        yield gcs
    finally:
        proc.terminate()
        proc.wait(10)


def gcs(*argv: str) -> int:
    return main(["gcs", *argv])


def test_arm_and_forced_disarm_in_flight_beside_another_ground_station(
        sitl: int, capsys: pytest.CaptureFixture[str]) -> None:
    url = f"udpout:127.0.0.1:{sitl}"
    raw = RawGcs(sitl)
    try:
        assert raw.wait(lambda: raw.armed() is False), "the raw GCS sees the vehicle"
        assert gcs("arm", "--url", url) == ExitCode.ACCEPTED
        assert "arm: ACCEPTED" in capsys.readouterr().out
        assert raw.wait(lambda: raw.armed() is True), "... and that it armed"
        # its own command is answered to it; the CLI's ACK was not
        raw.conn.mav.command_long_send(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, MSG_HEARTBEAT,
                                       0, 0, 0, 0, 0, 0)
        assert raw.wait(lambda: raw.of_type("COMMAND_ACK"))
        time.sleep(0.3)
        assert [m.command for m in raw.of_type("COMMAND_ACK")] == [MAV_CMD_REQUEST_MESSAGE]
        # take off from the pipe: throttle up in STABILIZE
        raw.throttle = 1800
        assert raw.wait(lambda: any(m.servo1_raw > 1700 for m in raw.of_type(
            "SERVO_OUTPUT_RAW")), 20), "the motors spin up for the climb"
        assert gcs("disarm", "--url", url) == ExitCode.FAILED
        err = capsys.readouterr().err
        assert "disarm: FAILED: Disarm: not landed (use force)" in err, err
        assert "disarm --force" in err
        assert raw.armed() is True
        assert gcs("disarm", "--force", "--url", url) == ExitCode.ACCEPTED
        assert "disarm (forced): ACCEPTED" in capsys.readouterr().out
        assert raw.wait(lambda: raw.armed() is False)
        assert [m.command for m in raw.of_type("COMMAND_ACK")] == [MAV_CMD_REQUEST_MESSAGE]
    finally:
        raw.close()


def test_no_autopilot_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    port = free_udp_port()
    assert gcs("arm", "--url", f"udpout:127.0.0.1:{port}", "--wait", "0.5") == \
        ExitCode.NO_COMPANION
    assert "no HEARTBEAT from the autopilot (compid 1)" in capsys.readouterr().err


def test_arm_disarm_encoding_and_words() -> None:
    for cmd, p1, p2 in ((arm_command(), 1, 0), (arm_command(True), 1, ARM_DISARM_FORCE),
                        (disarm_command(), 0, 0), (disarm_command(True), 0, ARM_DISARM_FORCE)):
        assert (cmd.command, cmd.params[0], cmd.params[1], cmd.target_compid) == \
            (MAV_CMD_COMPONENT_ARM_DISARM, p1, p2, AUTOPILOT_COMPID)
    assert command_from_words(["disarm", "force"]) == disarm_command(True)
    assert command_from_words(["arm"]) == arm_command()
    with pytest.raises(ArgumentError, match=r"usage: disarm \[force\]"):
        command_from_words(["disarm", "now"])


def test_arm_and_disarm_in_real_mavproxy(sitl: int, tmp_path: Any) -> None:
    from .mavproxy_run import require_mavproxy, run_mavproxy

    require_mavproxy()
    out = run_mavproxy(f"udpout:127.0.0.1:{sitl}", ["bimppi arm", "bimppi disarm"],
                       [r"bimppi: disarm: ACCEPTED"], tmp_path)
    assert "bimppi: arm: ACCEPTED" in out, out
    assert "bimppi: disarm: ACCEPTED" in out, out
