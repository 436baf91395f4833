"""Settings, URLs, mode names, signing keys, logs and sd_notify: the shell's small parts."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from bimppi_link.link import mav, settings
from bimppi_link.link.disk_writer import DiskWriter
from bimppi_link.link.logs import SAMPLE_HEADER, Logs, RotatingFile, read_samples
from bimppi_link.link.watchdog import Notifier
from bimppi_link.protocol import CONTRACT_MODES
from bimppi_link.schema import ConfigError

REPO = Path(__file__).resolve().parents[2]


def test_shipped_and_example_settings_load() -> None:
    s = settings.load()
    assert s.streams.attitude_hz == 200 and s.link.gcs_sysid == 255 and s.compid == 191
    ex = settings.load(REPO / "configs" / "companion.yaml")
    assert ex.link.signing_key_file and ex.logs.dir


@pytest.mark.parametrize(("key", "value", "named"), [
    ("streams.attitude_hz", 500, "streams.attitude_hz"),
    ("streams.attitude_hz", 49, "streams.attitude_hz"),
    ("link.autopilot_url", "bogus:1", "link.autopilot_url"),
    ("link.autopilot_url", "udpout::99999", "link.autopilot_url"),
    ("link.gcs_sysid", 0, "link.gcs_sysid"),
    ("autopilot.normal_mode", 51, "autopilot.normal_mode"),
    ("controller", "lqr", "controller"),
    ("guards.static_rate_deg_s", -1, "guards.static_rate_deg_s"),
])
def test_bad_settings_name_the_key(key: str, value: object, named: str) -> None:
    with pytest.raises(ConfigError) as exc:
        settings.load(None, {key: value})
    assert exc.value.key == named


def test_unknown_key_refused(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("streams:\n  attitude_hzz: 100\n")
    with pytest.raises(ConfigError) as exc:
        settings.load(f)
    assert exc.value.key == "streams.attitude_hzz"


def test_urls() -> None:
    assert str(mav.parse_url("udp:0.0.0.0:14550")) == "udpin:0.0.0.0:14550"
    assert str(mav.parse_url("udpout:127.0.0.1:14551")) == "udpout:127.0.0.1:14551"
    assert mav.parse_url("tcp:localhost:5760").scheme == "tcp"
    u = mav.parse_url("serial:/dev/ttyAMA0:921600")
    assert (u.address, u.baud) == ("/dev/ttyAMA0", 921600)
    assert mav.parse_url("/dev/serial0").baud is None
    for bad in ("", "udpout:1", "ftp:x:1", "udpout::14550", "serial:", "udp:h:0"):
        with pytest.raises(ValueError):
            mav.parse_url(bad)


def test_mode_names_extended_once() -> None:
    for number, name in CONTRACT_MODES.items():
        assert mav.mavutil.mode_mapping_acm[number] == name
        assert mav.mavutil.mode_mapping_byname(2)[name] == number
    assert mav.mode_name(51) == "INSPECT"


def test_signing_key_formats(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    for name in ("raw", "hex", "phrase", "empty"):  # owner-only, or refused (test_signing)
        (tmp_path / name).touch(0o600)
    raw.write_bytes(bytes(range(32)))
    assert mav.load_signing_key(raw) == bytes(range(32))
    hexf = tmp_path / "hex"
    hexf.write_text(bytes(range(32)).hex() + "\n")
    assert mav.load_signing_key(hexf) == bytes(range(32))
    phrase = tmp_path / "phrase"
    phrase.write_text("correct horse\n")
    assert len(mav.load_signing_key(phrase)) == 32
    empty = tmp_path / "empty"
    empty.write_text("")
    with pytest.raises(ValueError):
        mav.load_signing_key(empty)


def _write_rows(logs: Logs, n: int) -> None:
    """`n` sample rows 5 ms apart, flushed every 20 as the node's once-a-second report
    would, then closed."""
    for i in range(n):
        logs.sample(i * 0.005, 0.1, 0.09, 0.0, 0.1, 0.1, (1.0, 2.0, 3.0, 4.0),
                    (1500, 1400, 1600, 1500), 13.3, False, False, 0.2, 40.0, "I-PLAN")
        if i % 20 == 0:
            logs.flush()
    logs.close()


def test_sample_log_rotates_and_keeps_header(tmp_path: Path) -> None:
    s = settings.load(None, {"logs.dir": str(tmp_path), "logs.max_file_mb": 0.001,
                             "logs.keep_files": 3, "logs.min_free_mb": 0})
    logs = Logs(s.logs)
    _write_rows(logs, 200)
    files = sorted(tmp_path.glob("samples-*.csv"))
    assert 1 < len(files) <= 3
    for f in files:
        assert f.read_text().splitlines()[0] == SAMPLE_HEADER
        cols = read_samples(f)
        assert all(s == "I-PLAN" for s in cols["state"])


def test_sample_log_through_the_writer_thread_keeps_every_row_in_order(
        tmp_path: Path) -> None:
    """As the node runs it: rows kept by the loop, written and rotated on the writer."""
    s = settings.load(None, {"logs.dir": str(tmp_path), "logs.max_file_mb": 0.001,
                             "logs.keep_files": 1000, "logs.min_free_mb": 0})
    writer = DiskWriter()
    logs = Logs(s.logs, writer)
    _write_rows(logs, 200)
    assert writer.close(timeout_s=10.0)
    files = sorted(tmp_path.glob("samples-*.csv"), key=lambda f: int(f.stem.rsplit("-", 1)[1]))
    assert len(files) > 1  # it rotated
    t = [x for f in files for x in read_samples(f)["t_s"]]
    assert t == [round(i * 0.005, 3) for i in range(200)]


def test_free_space_floor_suspends_logging(tmp_path: Path) -> None:
    f = RotatingFile(tmp_path, "samples", "csv", "h", max_bytes=1 << 20, keep=5,
                     min_free_bytes=1 << 62)  # more than any disk: suspended at once
    assert f.suspended and f.file is None
    f.write("x")  # a no-op, never an exception
    f.flush()


def test_torn_last_line_is_ignored(tmp_path: Path) -> None:
    p = tmp_path / "samples-x.csv"
    p.write_text(SAMPLE_HEADER + "\n" + ",".join(["1"] * 20) + ",I,1\n1,2,3")
    assert len(read_samples(p)["t_s"]) == 1


def test_sd_notify(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = str(tmp_path / "notify")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(1)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    n = Notifier()
    assert n.enabled and n.watchdog_period_s == pytest.approx(1.0)
    n.ready("ok")
    assert server.recv(100) == b"READY=1\nSTATUS=ok"
    n.watchdog()
    assert server.recv(100) == b"WATCHDOG=1"
    server.close()
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert not Notifier().enabled and Notifier().notify("X") is False


def test_cli_registers_link_and_demo() -> None:
    from bimppi_link.cli import build_parser

    p = build_parser()
    a = p.parse_args(["link", "--autopilot", "udpout:127.0.0.1:14551", "--controller", "pid"])
    assert a.func is not None and a.controller == "pid"
    d = p.parse_args(["demo", "--plan", "top-bottom", "--json", "--speedup", "8"])
    assert d.plan == "top-bottom" and d.json


def test_cli_config_error_names_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from bimppi_link.cli import main

    f = tmp_path / "c.yaml"
    f.write_text("streams: {attitude_hz: 1000}\n")
    assert main(["link", "--config", str(f), "--duration", "0"]) == 2
    assert "streams.attitude_hz" in capsys.readouterr().err
