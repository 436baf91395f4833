"""`bimppi gcs mode|inspect|abort|status|watch` over loopback against a stand-in companion
(tests/gcs/responder.py): exit codes, printed outcomes, refusal reasons, signing."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest

from bimppi_link.cli import main
from bimppi_link.gcs.commands import ExitCode
from bimppi_link.gcs.keys import keygen, load_key
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_START,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
)

from .responder import FakeCompanion


def run(*argv: str) -> int:
    return main(["gcs", *argv])


def deny_inspect(msg: Any) -> tuple[int | None, str | None]:
    if msg.command == MAV_CMD_DO_SET_MODE and msg.param2 == 2:
        return MAV_RESULT_DENIED, "mode I refused: not landed on the pipe (roll 40 deg)"
    if msg.command == MAV_CMD_PLAN_START:
        return MAV_RESULT_TEMPORARILY_REJECTED, "plan busy: a plan is running"
    if msg.command == MAV_CMD_PLAN_ABORT:
        return MAV_RESULT_UNSUPPORTED, None
    return 0, None


def test_mode_accepted(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion() as fake:
        assert run("mode", "R", "--url", fake.url) == ExitCode.ACCEPTED
        assert fake.regime == 1
        msg = fake.received[-1]
        assert (msg.command, msg.param1, msg.param2) == (MAV_CMD_DO_SET_MODE, 1, 1)
        assert msg.get_srcSystem() == 255 and msg.get_srcComponent() == 190
    assert "mode R: ACCEPTED" in capsys.readouterr().out


@pytest.mark.parametrize("reason_first", [False, True])
def test_refusal_prints_reason(capsys: pytest.CaptureFixture[str], reason_first: bool) -> None:
    with FakeCompanion(deny_inspect, reason_first=reason_first) as fake:
        assert run("mode", "I", "--url", fake.url) == ExitCode.DENIED
        err = capsys.readouterr().err
        assert "mode I: DENIED: mode I refused: not landed on the pipe" in err
        assert run("inspect", "full", "--rate", "6", "--url", fake.url) == ExitCode.BUSY
        assert "TEMPORARILY_REJECTED: plan busy" in capsys.readouterr().err
        assert run("abort", "--url", fake.url) == ExitCode.FAILED
        assert "UNSUPPORTED (no reason given)" in capsys.readouterr().err


def test_plan_parameters_on_the_wire() -> None:
    with FakeCompanion() as fake:
        assert run("inspect", "bottom-top", "--rate", "4.5", "--direction", "-1",
                   "--url", fake.url) == 0
        msg = fake.received[-1]
        assert (msg.command, msg.param1, msg.param2, msg.param3) == (MAV_CMD_PLAN_START, 2,
                                                                     4.5, -1)
        assert run("abort", "--url", fake.url) == 0
        assert fake.received[-1].command == MAV_CMD_PLAN_ABORT


def test_silence_is_a_timeout(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion(lambda _m: (None, None)) as fake:
        assert run("abort", "--url", fake.url, "--timeout", "0.5") == ExitCode.TIMEOUT
    assert "no COMMAND_ACK" in capsys.readouterr().err


def test_no_companion(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"udpout:127.0.0.1:{free_udp_port()}"
    assert run("mode", "N", "--url", url, "--wait", "0.5") == ExitCode.NO_COMPANION
    assert "no HEARTBEAT from the companion" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ("inspect", "full", "--rate", "0"), ("inspect", "full", "--rate", "-2"),
    ("inspect", "sideways", "--rate", "5"), ("inspect", "full", "--rate", "5",
                                             "--direction", "2"),
    ("mode", "X"),
])
def test_local_validation_sends_nothing(argv: tuple[str, ...],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion() as fake:
        assert run(*argv, "--url", fake.url) == ExitCode.USAGE
        assert fake.received == []
    assert capsys.readouterr().err.startswith("bimppi gcs: ")


def test_gcs_sysid_is_configurable(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion(gcs_sysid=200) as fake:
        assert run("mode", "N", "--url", fake.url) == ExitCode.DENIED
        assert "is not the GCS" in capsys.readouterr().err
        assert run("mode", "N", "--url", fake.url, "--sysid", "200") == ExitCode.ACCEPTED


def test_signing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    key_file = keygen(tmp_path / "link.key")
    with FakeCompanion(key=load_key(key_file)) as fake:
        assert run("mode", "R", "--url", fake.url) == ExitCode.DENIED
        assert "unsigned command" in capsys.readouterr().err
        assert run("mode", "R", "--url", fake.url, "--signing-key", str(key_file)) == 0
        assert getattr(fake.received[-1], "_signed", False)
    other = keygen(tmp_path / "other.key")
    with FakeCompanion(key=load_key(key_file)) as fake:
        assert run("mode", "R", "--url", fake.url, "--signing-key", str(other)) in (
            ExitCode.DENIED, ExitCode.TIMEOUT, ExitCode.NO_COMPANION)
        assert fake.regime == 0


def test_bad_key_file_is_a_usage_error(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.key"
    bad.write_bytes(b"short")
    bad.chmod(0o600)
    assert run("mode", "N", "--signing-key", str(bad), "--wait", "0.1") == ExitCode.USAGE
    assert "exactly 32 bytes" in capsys.readouterr().err


def test_status_once(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion() as fake:
        fake.regime = 2
        assert run("status", "--once", "--duration", "0.8", "--url", fake.url) == 0
    out = capsys.readouterr().out
    assert "companion  I" in out and "heartbeat" in out and "191:HEARTBEAT" in out


def test_status_once_without_anything(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"udpout:127.0.0.1:{free_udp_port()}"
    assert run("status", "--once", "--duration", "0.3", "--url", url) == ExitCode.NO_COMPANION
    assert "never" in capsys.readouterr().out


def test_watch_terminal(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion() as fake:
        assert run("watch", "--terminal", "--samples", "3", "--hz", "10", "--url",
                   fake.url) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and "roll" in lines[1]


def test_watch_bar() -> None:
    from bimppi_link.gcs.watch import error_bar

    assert error_bar(0.0).strip() == "|"
    assert error_bar(15.0).endswith("+" * 15)
    assert error_bar(-100.0).lstrip().startswith("<")
    assert "?" in error_bar(None)
    assert len(error_bar(3.0)) == len(error_bar(-3.0)) == 31
    _ = io.StringIO()
