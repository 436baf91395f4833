"""`bimppi dev` (issue 12): one command starts the SITL vehicle and the companion behind
one ground-station port; two ground stations (one on the port, one an --out target) both
see the companion's and the autopilot's heartbeats and get their own answers; Ctrl-C or
SIGTERM stops everything, and no child outlives the session, not even a SIGKILLed one."""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sitl_rig import Peer

from bimppi_link.gcs.commands import ExitCode, arm_command
from bimppi_link.gcs.connection import GcsConnection
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    AUTOPILOT_COMPID,
    COMPANION_COMPID,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_RESULT_ACCEPTED,
    MSG_HEARTBEAT,
)
from sitl.session import Router

REPO = Path(__file__).resolve().parents[2]


def alive(pid: int) -> bool:
    """Running (a zombie waiting for its parent counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


class Session:
    def __init__(self, tmp: Path, *extra: str) -> None:
        self.gcs_port, self.out_port = free_udp_port(), free_udp_port()
        self.out = Peer(self.gcs_port, 200, listen_port=self.out_port)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bimppi_link", "dev", "--gcs-port", str(self.gcs_port),
             "--out", f"127.0.0.1:{self.out_port}", "--log-dir", str(tmp), *extra],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.banner: list[str] = []
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.banner.append(line)
            if "Ctrl-C stops everything" in line:
                break
        first = self.banner[0] if self.banner else ""
        self.pids = [int(w.rstrip("),;")) for w in first.split() if w.rstrip("),;").isdigit()]
        assert len(self.pids) == (3 if "--mavproxy" in extra else 2), self.banner

    def finish(self, sig: int, lines: queue.Queue[str] | None = None) -> tuple[int, str]:
        """Signal the session, wait for it; what it printed after the banner (`lines`: the
        queue a reader thread fills, if one owns its stdout)."""
        self.proc.send_signal(sig)
        if lines is None:
            out, _ = self.proc.communicate(timeout=30)
        else:
            self.proc.wait(30)
            time.sleep(0.2)  # the reader's last lines
            out = "".join(lines.get() for _ in range(lines.qsize()))
        self.out.close()
        return self.proc.returncode, out

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self.out.close()


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Session]:
    s = Session(tmp_path)
    yield s
    s.close()


def test_two_ground_stations_then_ctrl_c(session: Session) -> None:
    assert f"udp 127.0.0.1:{session.gcs_port}" in "".join(session.banner)
    with GcsConnection(f"udpout:127.0.0.1:{session.gcs_port}") as gcs:
        assert gcs.wait_companion(30) == 1, "the companion's HEARTBEAT through the session"
        assert gcs.wait_companion(5, compid=AUTOPILOT_COMPID) == 1, "... and the autopilot's"
        out = session.out  # the --out target speaks too (from its own port)
        out.send(out.mav.heartbeat_encode(6, 8, 0, 0, 0))
        verdict = gcs.run_command(arm_command(), 5.0)
        assert verdict.exit_code == ExitCode.ACCEPTED, verdict.summary
        out.received()  # empty its socket's buffer first (200 Hz ATTITUDE fills it)
        out.send(out.mav.command_long_encode(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, MSG_HEARTBEAT,
                                             0, 0, 0, 0, 0, 0))
        end = time.monotonic() + 10
        while time.monotonic() < end and not [
                m for m in out.of_type("COMMAND_ACK") if m.target_system == 200]:
            time.sleep(0.05)
        acks = [m for m in out.of_type("COMMAND_ACK") if m.target_system == 200]
        assert [(m.command, m.result) for m in acks] == \
            [(MAV_CMD_REQUEST_MESSAGE, MAV_RESULT_ACCEPTED)]
        end = time.monotonic() + 5  # the companion's comes once a second
        while time.monotonic() < end and COMPANION_COMPID not in {
                m.get_srcComponent() for m in out.of_type("HEARTBEAT")}:
            time.sleep(0.05)
        beats = {m.get_srcComponent() for m in out.of_type("HEARTBEAT")}
        assert {AUTOPILOT_COMPID, COMPANION_COMPID} <= beats, \
            sorted({(m.get_type(), m.get_srcComponent()) for m in out.seen})
    code, text = session.finish(signal.SIGINT)
    assert code == 0, text
    assert "companion stopped (exit code 0)" in text and "vehicle stopped" in text
    assert not any(alive(p) for p in session.pids)


def test_sigterm_stops_everything(session: Session) -> None:
    code, text = session.finish(signal.SIGTERM)
    assert code == 0, text
    assert not any(alive(p) for p in session.pids)


def test_no_child_outlives_a_killed_session(session: Session) -> None:
    session.proc.kill()
    session.proc.wait(10)
    end = time.monotonic() + 20
    while time.monotonic() < end and any(alive(p) for p in session.pids):
        time.sleep(0.1)
    assert not any(alive(p) for p in session.pids)


def test_a_taken_port_and_a_bad_out_are_named(tmp_path: Path) -> None:
    port = free_udp_port()
    holder = Router(port, [], [])
    try:
        r = subprocess.run([sys.executable, "-m", "bimppi_link", "dev", "--gcs-port",
                            str(port), "--log-dir", str(tmp_path)], cwd=REPO,
                           capture_output=True, text=True, timeout=30)
    finally:
        holder.close()
    assert r.returncode == 2 and f"udp 127.0.0.1:{port}" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "bimppi_link", "dev", "--out", "nowhere"],
                       cwd=REPO, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "--out 'nowhere'" in r.stderr, r.stderr
    assert not os.listdir(tmp_path)


def test_with_mavproxy(tmp_path: Path) -> None:
    pytest.importorskip("MAVProxy")
    s = Session(tmp_path, "--mavproxy", "--mavproxy-arg=--non-interactive",
                "--mavproxy-arg=--no-state", "--mavproxy-arg=--cmd=bimppi arm")
    try:
        assert s.proc.stdout is not None
        lines: queue.Queue[str] = queue.Queue()
        stdout = s.proc.stdout
        threading.Thread(target=lambda: [lines.put(x) for x in stdout], daemon=True).start()
        seen = []
        end = time.monotonic() + 60
        while time.monotonic() < end and not any("bimppi: arm: ACCEPTED" in x for x in seen):
            with contextlib.suppress(queue.Empty):  # MAVProxy shares the session's terminal
                seen.append(lines.get(timeout=0.2))
        assert any("bimppi: arm: ACCEPTED" in x for x in seen), "".join(seen)
        code, text = s.finish(signal.SIGTERM, lines)
        assert code == 0, text
        assert "mavproxy stopped" in text
        assert not any(alive(p) for p in s.pids)
    finally:
        s.close()


def test_a_child_that_fails_ends_the_session_with_its_log(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "bimppi_link", "dev", "--gcs-port",
                        str(free_udp_port()), "--log-dir", str(tmp_path), "--vehicle-config",
                        str(tmp_path / "missing.yaml")], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "companion exited with code 2" in r.stderr, r.stderr
    assert "missing.yaml" in r.stderr  # the end of its log says why
    assert "vehicle stopped" in r.stdout


def test_the_router_answers_only_the_system_that_asked() -> None:
    vehicle = Peer(None, 1, 1)  # stands in for the vehicle's GCS port
    gcs_port = free_udp_port()
    router = Router(gcs_port, [vehicle.sock.getsockname()[1]], [])
    a, b = Peer(gcs_port, 255), Peer(gcs_port, 200)
    try:
        for peer in (a, b):
            peer.send(peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
        router_side = None
        for _ in range(50):
            router.pump(0.02)
            try:
                _data, router_side = vehicle.sock.recvfrom(65535)
                break
            except BlockingIOError:
                continue
        assert router_side is not None
        mav = vehicle.mav
        for msg in (mav.command_ack_encode(MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 200, 190),
                    mav.heartbeat_encode(2, 3, 81, 0, 4)):
            vehicle.sock.sendto(msg.pack(mav), router_side)
        for _ in range(10):
            router.pump(0.02)
        assert [m.target_system for m in b.of_type("COMMAND_ACK")] == [200]
        assert not a.of_type("COMMAND_ACK")
        assert a.of_type("HEARTBEAT") and b.of_type("HEARTBEAT")  # no target: everyone
    finally:
        router.close()
        for peer in (vehicle, a, b):
            peer.close()
