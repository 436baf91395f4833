"""End to end: `bimppi gcs` and the MAVProxy module against the real companion (`bimppi
link`) driving the SITL vehicle (`python -m sitl`), all over loopback.

Topology (as on the bench): SITL <-udp-> companion (--autopilot), companion <-udp-> GCS
(--gcs, commands and companion telemetry), SITL's GCS port <-udp-> GCS (--telemetry-url,
autopilot telemetry). The vehicle starts armed on top of the pipe (scenario pipe-top).
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from bimppi_link.cli import main
from bimppi_link.gcs.commands import ExitCode
from bimppi_link.gcs.keys import keygen
from bimppi_link.gcs.report import compute_metrics, read_csv
from bimppi_link.processes import free_udp_port

from .mavproxy_run import REPO, require_mavproxy, run_mavproxy


def _have(module: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


pytestmark = pytest.mark.skipif(
    not (_have("sitl.server") and _have("bimppi_link.link.node")),
    reason="needs the SITL vehicle (sitl/) and the companion (bimppi_link/link/) in this tree")


@dataclass
class Stack:
    gcs_url: str  # the companion's GCS port
    telemetry_url: str  # the SITL autopilot's GCS port
    log_dir: Path
    procs: list[subprocess.Popen[bytes]]

    def args(self, *extra: str) -> list[str]:
        return ["--url", self.gcs_url, "--telemetry-url", self.telemetry_url, *extra]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    return env


@contextlib.contextmanager
def stack(tmp: Path, signing_key: Path | None = None) -> Iterator[Stack]:
    pc, ps, pg = free_udp_port(), free_udp_port(), free_udp_port()
    logs = tmp / "logs"
    sitl_log = open(tmp / "sitl.log", "wb")  # noqa: SIM115
    link_log = open(tmp / "link.log", "wb")  # noqa: SIM115
    procs = [subprocess.Popen(
        [sys.executable, "-m", "sitl", "--companion", f"udpin:127.0.0.1:{pc}", "--gcs",
         f"udpin:127.0.0.1:{ps}", "--scenario", "pipe-top", "--duration", "600",
         "--lockstep", "2"],  # the host's load cannot make the autopilot HOLD
        cwd=tmp, env=_env(), stdout=sitl_log, stderr=subprocess.STDOUT)]
    # The tuned controller, as an operator flies it: with the paper's weights a plan aborted
    # on the side of the pipe (45-60 deg) may not be held against gravity.
    link_cmd = [sys.executable, "-m", "bimppi_link", "link", "--autopilot",
                f"udpout:127.0.0.1:{pc}", "--gcs", f"udpin:127.0.0.1:{pg}", "--log-dir",
                str(logs), "--vehicle-config", "tuned"]
    if signing_key is not None:
        link_cmd += ["--signing-key", str(signing_key)]
    procs.append(subprocess.Popen(link_cmd, cwd=tmp, env=_env(), stdout=link_log,
                                  stderr=subprocess.STDOUT))
    s = Stack(f"udpout:127.0.0.1:{pg}", f"udpout:127.0.0.1:{ps}", logs, procs)
    try:
        _wait_ready(s, tmp)
        yield s
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        sitl_log.close()
        link_log.close()


def _wait_ready(s: Stack, tmp: Path) -> None:
    """Until the companion is up and streaming ATTITUDE from an armed vehicle."""
    from bimppi_link.gcs.connection import GcsConnection
    from bimppi_link.gcs.status import StatusModel

    model = StatusModel()
    with GcsConnection(s.gcs_url, telemetry_urls=[s.telemetry_url]) as conn:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            msg = conn.recv(0.2)
            if msg is not None:
                model.feed(msg, time.monotonic())
            v = model.status.values
            if model.status.ap_armed and v.get("LNK_RATE", 0) > 50:
                return
    logs = "\n".join((tmp / n).read_text(errors="replace")[-2000:]
                     for n in ("sitl.log", "link.log"))
    pytest.fail(f"SITL + companion did not come up:\n{logs}")


def gcs(*argv: str) -> int:
    return main(["gcs", *argv])


def gcs_when_ready(*argv: str, tries: int = 20) -> int:
    """Repeat a command while the companion answers TEMPORARILY_REJECTED (e.g. during the
    collective ramp into I), as an operator would."""
    for _ in range(tries):
        code = gcs(*argv)
        if code != ExitCode.BUSY:
            return code
        time.sleep(0.5)
    return code


def test_flight_commands_status_and_report(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    with stack(tmp_path) as s:
        # 2.5 s: the companion's loop statistics come once a second
        assert gcs("status", "--once", "--duration", "2.5", *s.args()) == 0
        out = capsys.readouterr().out
        assert "autopilot  STABILIZE (N)  ARMED" in out and "companion  N" in out, out
        assert "AP:ATTITUDE" in out and "companion loop" in out, out

        # refusal: plans run only in I (the reason comes from the companion, reassembled)
        assert gcs("inspect", "full", "--rate", "6", *s.args()) == ExitCode.DENIED
        err = capsys.readouterr().err
        assert "DENIED: PLAN_START refused: state:" in err, err

        assert gcs_when_ready("mode", "I", *s.args()) == ExitCode.ACCEPTED
        assert "mode I: ACCEPTED" in capsys.readouterr().out

        # above the companion's configured maximum (20 deg/s by default)
        assert gcs_when_ready("inspect", "full", "--rate", "100", *s.args()) == ExitCode.DENIED
        err = capsys.readouterr().err
        assert "rate" in err and "above" in err, err
        assert gcs_when_ready("inspect", "full", "--rate", "10", *s.args()) == ExitCode.ACCEPTED
        assert gcs("inspect", "full", "--rate", "10", *s.args()) == ExitCode.BUSY
        assert "TEMPORARILY_REJECTED" in capsys.readouterr().err

        assert gcs("watch", "--terminal", "--samples", "4", "--hz", "4", *s.args()) == 0
        watch = capsys.readouterr().out
        assert watch.count("INSPECT") >= 3, watch
        assert gcs("status", "--once", "--duration", "1", *s.args()) == 0
        out = capsys.readouterr().out
        assert "INSPECT (I)" in out and "companion  I" in out and "ACTIVE" in out, out
        # the companion's live reference (LNK_REF) reaches the ground station: ref and error
        live = next(line for line in out.splitlines() if line.strip().startswith("roll "))
        assert "?°" not in live, live  # an unknown value renders as a padded '?°'

        assert gcs("abort", *s.args()) == ExitCode.ACCEPTED
        assert gcs("mode", "N", *s.args()) in (ExitCode.ACCEPTED, ExitCode.DENIED)
        capsys.readouterr()
        time.sleep(1.5)  # the companion flushes its logs once a second
    # the companion's recorded per-sample log -> report
    logs = sorted(s.log_dir.glob("samples-*.csv"))
    assert logs, list(s.log_dir.iterdir())
    samples = read_csv(logs[-1])
    m = compute_metrics(samples)
    assert m.inspect_samples > 100 and m.error_max_abs_deg is not None
    out_dir = tmp_path / "report"
    assert gcs("report", str(logs[-1]), "--out", str(out_dir), "--json",
               *(["--no-plots"] if not _have("matplotlib") else [])) == 0
    assert (out_dir / "metrics.json").is_file()


def test_signed_companion_refuses_unsigned(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    key = keygen(tmp_path / "link.key")
    with stack(tmp_path, signing_key=key) as s:
        assert gcs("mode", "R", *s.args()) == ExitCode.DENIED
        assert "unsigned command" in capsys.readouterr().err
        other = keygen(tmp_path / "other.key")
        assert gcs("mode", "R", *s.args("--signing-key", str(other))) != ExitCode.ACCEPTED
        capsys.readouterr()
        assert gcs("abort", *s.args("--signing-key", str(key))) in (ExitCode.ACCEPTED,
                                                                    ExitCode.DENIED)
        out = capsys.readouterr()
        assert "signing" not in out.err, out.err  # refused, if at all, for another reason


def test_mavproxy_module_against_the_companion(tmp_path: Path) -> None:
    require_mavproxy()
    with stack(tmp_path) as s:
        out = run_mavproxy(
            s.gcs_url, ["bimppi inspect full --rate 6", "bimppi mode I",
                        "bimppi inspect top-bottom --rate 50", "bimppi abort"],
            [r"bimppi: abort: (ACCEPTED|DENIED|TEMPORARILY_REJECTED)"], tmp_path,
            deadline_s=45)
    assert "bimppi: inspect full 6 deg/s direction +1: DENIED: PLAN_START refused" in out, out
    assert "bimppi: mode I: ACCEPTED" in out, out
    # refused: above the maximum rate, or busy while the collective ramps into I
    assert re.search(r"bimppi: inspect top-bottom 50 deg/s direction \+1: "
                     r"(DENIED|TEMPORARILY_REJECTED): PLAN_START", out), out
    assert "bimppi: abort: ACCEPTED" in out or "bimppi: abort: DENIED" in out, out
