"""The companion's links as a user meets them: a serial autopilot over a pseudo-terminal pair
that disappears and comes back, the warning while no autopilot speaks, start-up lines that
list the links, and a busy port named in the error. Real sockets, a real pty, pymavlink peers."""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link import config
from bimppi_link.link import settings as companion_settings
from bimppi_link.link.node import Node
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import COMPANION_COMPID, MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ATTITUDE

from .fakes import FakeAutopilot, wait_for

ROOT = Path(__file__).resolve().parents[2]


class SerialAutopilot:
    """An autopilot on the master side of a pty whose slave is reachable as `link`."""

    def __init__(self, link: Path, sysid: int = 7) -> None:
        self.master, slave = os.openpty()
        os.set_blocking(self.master, False)
        tty.setraw(slave)  # as a UART: no echo of what the autopilot sends before we open
        link.symlink_to(os.ttyname(slave))
        os.close(slave)
        self.link = link
        self.mav = mavlink2.MAVLink(self, sysid, 1)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def write(self, buf: bytes) -> None:
        with contextlib.suppress(BlockingIOError):  # nobody reads the other side yet
            os.write(self.master, buf)

    def _run(self) -> None:
        boot_ms = 1000
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                self.mav.heartbeat_send(2, 3, 1, 0, 4)
            boot_ms += 20
            self.mav.attitude_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            try:
                data = os.read(self.master, 65536)
            except (BlockingIOError, OSError):
                data = b""
            try:
                msgs = self.parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises on some garbage; the autopilot goes on
                msgs = []
            self.received += [m for m in msgs if m.get_type() != "BAD_DATA"]
            time.sleep(0.02)

    def heard(self, mtype: str, cond: Callable[[Any], bool] = lambda m: True) -> list[Any]:
        return [m for m in list(self.received) if m.get_type() == mtype and cond(m)]

    def unplug(self) -> None:
        self._stop.set()
        self._thread.join(2)
        os.close(self.master)
        self.link.unlink()


def run_node(overrides: dict[str, object], tmp: Path) -> tuple[Node, threading.Thread]:
    node = Node(companion_settings.load(None, {"logs.dir": str(tmp / "logs"), **overrides}),
                config.load())
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    return node, thread


def test_a_serial_autopilot_that_disappears_and_comes_back(tmp_path: Path,
                                                            caplog: pytest.LogCaptureFixture
                                                            ) -> None:
    caplog.set_level(logging.INFO, logger="bimppi.link")
    device = tmp_path / "ttyAP"
    ap = SerialAutopilot(device)
    node, thread = run_node({"link.autopilot_url": f"serial:{device}:921600",
                             "link.heartbeat_timeout_s": 0.5,
                             "streams.attitude_hz": 50.0}, tmp_path)
    try:
        wait_for(lambda: node.sysid == 7)
        wait_for(lambda: ap.heard("HEARTBEAT", lambda m: m.get_srcComponent() ==
                                  COMPANION_COMPID))
        def asks_attitude(m: Any) -> bool:
            return m.command == MAV_CMD_SET_MESSAGE_INTERVAL and int(m.param1) == MSG_ATTITUDE

        wait_for(lambda: ap.heard("COMMAND_LONG", asks_attitude))
        ap.unplug()  # the cable is pulled: the device node goes away
        time.sleep(1.5)
        assert thread.is_alive() and not node.ap.connected
        ap = SerialAutopilot(device)  # ... and is plugged in again
        wait_for(lambda: node.ap.connected, 10.0)
        # heard again after a link loss: the streams are asked for again on the new device
        wait_for(lambda: ap.heard("COMMAND_LONG", asks_attitude), 10.0)
        assert thread.is_alive()
        assert f"autopilot link serial:{device}:921600: lost" in caplog.text
        assert f"autopilot link serial:{device}:921600: open again" in caplog.text
    finally:
        node.stop()
        thread.join(5)
        node.close()
        ap.unplug()


def test_a_silent_autopilot_is_warned_about_with_what_is_awaited(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="bimppi.link")
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    node, thread = run_node({"link.autopilot_url": url, "link.silence_warning_s": 1.0,
                             "link.silence_repeat_s": 1.0}, tmp_path)
    ap = None
    try:
        expected = (f"waiting for a HEARTBEAT from any sysid, compid 1, on the autopilot "
                    f"link {url}")
        wait_for(lambda: caplog.text.count(expected) >= 2, 10.0)  # repeated at the slow rate
        ap = FakeAutopilot(port, sysid=7).start()
        wait_for(lambda: node.sysid == 7)
        heard = caplog.text.count("no autopilot for")
        time.sleep(1.2)
        assert caplog.text.count("no autopilot for") == heard  # not while it speaks
        ap.stop()
        ap = None
        wait_for(lambda: f"waiting for any message from sysid 7, compid 1, on the autopilot "
                         f"link {url}" in caplog.text, 10.0)
    finally:
        node.stop()
        thread.join(5)
        node.close()
        if ap is not None:
            ap.stop()


def bimppi_link(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "bimppi_link", "link", *args],
                          capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)


def test_start_up_lists_the_links_and_silence_is_warned(tmp_path: Path) -> None:
    ap_port, gcs_port = free_udp_port(), free_udp_port()
    cfg = tmp_path / "companion.yaml"
    cfg.write_text("link:\n  silence_warning_s: 0.5\n  silence_repeat_s: 1.0\n")
    done = bimppi_link("--config", str(cfg), "--autopilot", f"udpin:127.0.0.1:{ap_port}",
                       "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--sysid", "3",
                       "--log-dir", str(tmp_path / "logs"), "--duration", "3")
    assert done.returncode == 0, done.stderr
    err = done.stderr
    assert (f"configuration: settings {cfg.resolve()} over the shipped defaults; vehicle "
            "configuration tuned (shipped bimppi_link/data/tuned.yaml)") in err
    assert (f"autopilot link udpin:127.0.0.1:{ap_port}: open (listening on udp "
            f"127.0.0.1:{ap_port})") in err
    assert f"GCS link udpin:127.0.0.1:{gcs_port}: open (listening" in err
    assert err.count("no autopilot for") >= 2, err
    assert (f"waiting for a HEARTBEAT from sysid 3, compid 1, on the autopilot link "
            f"udpin:127.0.0.1:{ap_port}") in err


def test_the_configuration_origin_is_named(tmp_path: Path) -> None:
    from bimppi_link.link.cli import configuration_origin

    mine = tmp_path / "heavy.yaml"
    assert configuration_origin(None, str(mine)) == (
        "shipped settings (bimppi_link/data/companion.yaml); vehicle configuration heavy "
        f"({mine.resolve()})")
    assert configuration_origin(None, "paper").endswith(
        "vehicle configuration paper (shipped bimppi_link/data/paper.yaml)")


def test_a_busy_port_is_named(tmp_path: Path) -> None:
    import socket

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    port = taken.getsockname()[1]
    try:
        done = bimppi_link("--autopilot", f"udpin:127.0.0.1:{port}",
                           "--log-dir", str(tmp_path / "logs"), "--duration", "1")
    finally:
        taken.close()
    assert done.returncode == 1
    assert (f"bimppi link: autopilot link udpin:127.0.0.1:{port}: cannot listen: address "
            "already in use") in done.stderr


def test_only_the_udp_links_select_found_readable_are_received_from(tmp_path: Path) -> None:
    """A receive on a silent datagram link costs a system call and finds nothing: the
    loop asks only the links select reported, and still gets what arrives on either."""
    ap_port, gcs_port = free_udp_port(), free_udp_port()
    node = Node(companion_settings.load(None, {
        "link.autopilot_url": f"udpin:127.0.0.1:{ap_port}",
        "link.gcs_url": f"udpin:127.0.0.1:{gcs_port}", "logs.dir": str(tmp_path / "logs")}),
        config.load())
    asked = {"autopilot": 0, "GCS": 0}

    def counting(conn: Any) -> None:
        receive = conn.recv_batch

        def recv_batch(*args: Any, **kwargs: Any) -> list[Any]:
            asked[conn.name] += 1
            return receive(*args, **kwargs)
        conn.recv_batch = recv_batch

    for conn in node.links:
        counting(conn)
    try:
        node.run(0.3)  # nothing sent: nothing to receive
        assert asked == {"autopilot": 0, "GCS": 0}
        gcs = mavlink2.MAVLink(None, 255, 190)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(bytes(gcs.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs)),
                     ("127.0.0.1", gcs_port))
        node.run(0.3)
        assert asked["GCS"] >= 1 and asked["autopilot"] == 0
        assert node.gcs is not None and node.gcs.inputs.decoded == 1
    finally:
        node.close()
