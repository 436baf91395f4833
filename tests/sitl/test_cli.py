"""The `sitl` command: exits cleanly, names a taken port, honours --duration and signals."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys

from bimppi_link.cli import build_parser
from bimppi_link.processes import free_udp_port


def test_bimppi_cli_registers_sitl() -> None:
    args = build_parser().parse_args(["sitl", "--speedup", "3", "--seed", "2"])
    assert args.command == "sitl" and args.speedup == 3 and callable(args.func)


def test_taken_port_is_exit_2_naming_the_port() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "sitl", "--companion",
                            f"udpin:127.0.0.1:{port}", "--gcs", "none"],
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert str(port) in r.stderr and "in use" in r.stderr


def test_bad_scenario_is_exit_2() -> None:
    r = subprocess.run([sys.executable, "-m", "sitl", "--scenario", "nope", "--gcs", "none",
                        "--companion", f"udpin:127.0.0.1:{free_udp_port()}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "pipe-top" in r.stderr


def test_duration_and_truth_log(tmp_path) -> None:
    log = tmp_path / "truth.csv"
    r = subprocess.run([sys.executable, "-m", "sitl", "--scenario", "pipe-to-floor",
                        "--speedup", "50", "--duration", "2", "--truth-log", str(log),
                        "--companion", f"udpin:127.0.0.1:{free_udp_port()}", "--gcs", "none"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert len(log.read_text().splitlines()) == 1 + 200


def test_sigterm_is_a_graceful_stop() -> None:
    p = subprocess.Popen([sys.executable, "-m", "sitl", "--companion",
                          f"udpin:127.0.0.1:{free_udp_port()}", "--gcs", "none"],
                         stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None
    first = p.stderr.readline()  # printed once the handlers are installed
    assert "bimppi sitl: vehicle sysid 1" in first
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0
    assert "stopped at t =" in err
