"""Start a patched ArduCopter SITL flown on the project's JSON physics backend.

    bimppi sitl --json-backend          (python -m sitl --json-backend: the pipe world)
    arducopter --model JSON ...         (the real firmware, lockstep with the backend)

both on loopback, in a temporary directory (ArduPilot writes eeprom.bin, logs/ and
terrain/ into its working directory). The companion's MAVLink link is ArduPilot's SERIAL0
as ``udpclient`` to a free port, so a client connects with ``udpin:127.0.0.1:PORT``; a
second link (SERIAL1) goes to another free port for a ground station.

Environment:
    BIMPPI_ARDUPILOT_SITL       path of the arducopter SITL binary (required; it is copied
                                into the run directory first, so a rebuild cannot change it
                                under a running test)
    BIMPPI_ARDUPILOT_DEFAULTS   ArduCopter's default parameter file(s), comma-separated:
                                Tools/autotest/default_params/copter.parm of the ArduPilot
                                tree (required: its accelerometer calibration and RC ranges
                                let the arming checks pass, which the suites run enabled)
    BIMPPI_ARDUPILOT_SPEEDUP    ArduPilot --speedup (default 1)
    BIMPPI_ARDUPILOT_INSTANCE   ArduPilot -I (default 7: its fixed ports are 5760 + 10 I ...)
    BIMPPI_ARDUPILOT_BOOT_TIMEOUT  wall seconds to wait for a usable autopilot (default 180)
    BIMPPI_ARDUPILOT_EXTRA_PARAMS  more parameter files, comma-separated, loaded last

The harness is also the pilot's transmitter: SITL's RC input (UDP 5501 + 10 x instance)
gets sticks centred, throttle low and the mode switch (RC5, FLTMODE_CH) in position 1
(FLTMODE1 = STABILIZE). SITL's built-in RC otherwise holds RC5 at 1800, i.e. position 6
(REVERSE on this frame), and ArduPilot would boot in REVERSE.

Parameters: the defaults above, then firmware_patch/params/bimppi.parm from this
repository, then tests/ardupilot/sitl-overrides.parm (SITL-only relaxations).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bimppi_link.processes import free_udp_port

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
FRAME_PARAMS = REPO / "firmware_patch" / "params" / "bimppi.parm"
SITL_OVERRIDES = HERE / "sitl-overrides.parm"

ENV_BINARY = "BIMPPI_ARDUPILOT_SITL"
ENV_DEFAULTS = "BIMPPI_ARDUPILOT_DEFAULTS"
ENV_SPEEDUP = "BIMPPI_ARDUPILOT_SPEEDUP"
ENV_INSTANCE = "BIMPPI_ARDUPILOT_INSTANCE"
ENV_BOOT_TIMEOUT = "BIMPPI_ARDUPILOT_BOOT_TIMEOUT"
ENV_EXTRA_PARAMS = "BIMPPI_ARDUPILOT_EXTRA_PARAMS"

RCIN_BASE_PORT = 5501  # ArduPilot SITL's RC input, + 10 x instance
# 8 channels, us; 0 leaves a channel at SITL's default
PILOT_RC = (1500, 1500, 1000, 1500, 1000, 0, 0, 0)

# EKF_STATUS_REPORT flags the harness waits for before handing the autopilot over
EKF_ATTITUDE = 1
EKF_VELOCITY_VERT = 4
EKF_POS_VERT_ABS = 32
EKF_UNINITIALIZED = 1024
EKF_READY = EKF_ATTITUDE | EKF_VELOCITY_VERT | EKF_POS_VERT_ABS
MSG_EKF_STATUS_REPORT = 193
MSG_SYS_STATUS = 1
# SYS_STATUS health bit ArduPilot sets while its pre-arm checks (ARMING_CHECK) pass
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000


def skip_reason() -> str | None:
    """Why the ArduPilot tests cannot run here, or None."""
    binary = os.environ.get(ENV_BINARY)
    if not binary:
        return (f"{ENV_BINARY} not set: no patched ArduCopter SITL binary to run against "
                "(see docs/ardupilot-sitl.md)")
    if not os.access(binary, os.X_OK):
        return f"{ENV_BINARY}={binary} is not an executable file"
    if not FRAME_PARAMS.is_file():
        return ("firmware_patch/params/bimppi.parm is missing from this checkout: the "
                "frame parameters of the patched firmware are needed")
    if not _files(ENV_DEFAULTS):
        return (f"{ENV_DEFAULTS} not set: name ArduCopter's "
                "Tools/autotest/default_params/copter.parm (its sensor calibration lets the "
                "arming checks pass; see docs/ardupilot-sitl.md)")
    for env in (ENV_DEFAULTS, ENV_EXTRA_PARAMS):
        for d in _files(env):
            if not d.is_file():
                return f"{env}: {d} is not a file"
    return None


def _files(env: str) -> list[Path]:
    raw = os.environ.get(env, "")
    return [Path(p).resolve() for p in raw.split(",") if p.strip()]


class HarnessError(RuntimeError):
    pass


def _tail(path: Path, n: int = 40) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join(lines[-n:])


def _nice() -> None:  # in the child: ArduPilot and the backend yield to the tests
    os.nice(5)


@dataclass
class ArduPilotSitl:
    """One ArduCopter SITL + JSON backend pair. `start()`, then `url`, then `stop()`."""

    workdir: Path
    binary: Path = field(default_factory=lambda: Path(os.environ[ENV_BINARY]))
    speedup: float = field(default_factory=lambda: float(os.environ.get(ENV_SPEEDUP, "1")))
    instance: int = field(default_factory=lambda: int(os.environ.get(ENV_INSTANCE, "7")))
    boot_timeout_s: float = field(
        default_factory=lambda: float(os.environ.get(ENV_BOOT_TIMEOUT, "180")))
    seed: int = 0
    scenario: str | None = None  # backend start pose (a sitl scenario name or file)
    extra_params: list[Path] = field(default_factory=lambda: _files(ENV_EXTRA_PARAMS))
    json_port: int = field(default_factory=free_udp_port)
    mav_port: int = field(default_factory=free_udp_port)
    gcs_port: int = field(default_factory=free_udp_port)
    throttle_us: int = PILOT_RC[2]  # the pilot's RC3, as last sent
    backend: subprocess.Popen[bytes] | None = None
    autopilot: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        """The companion's connection string (ArduPilot SERIAL0 sends to it)."""
        return f"udpin:127.0.0.1:{self.mav_port}"

    @property
    def gcs_url(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    @property
    def backend_log(self) -> Path:
        return self.workdir / "backend.log"

    @property
    def autopilot_log(self) -> Path:
        return self.workdir / "arducopter.log"

    @property
    def truth_log(self) -> Path:
        return self.workdir / "truth.csv"

    def param_files(self) -> list[Path]:
        return [*_files(ENV_DEFAULTS), FRAME_PARAMS, SITL_OVERRIDES, *self.extra_params]

    def command(self, binary: Path) -> list[str]:
        return [str(binary), "--model", "JSON", "--speedup", f"{self.speedup:g}",
                "--defaults", ",".join(str(p) for p in self.param_files()),
                f"-I{self.instance}",
                # after -I, which would add 10 x instance to it
                "--sim-port-out", str(self.json_port),
                "--serial0", f"udpclient:127.0.0.1:{self.mav_port}",
                "--serial1", f"udpclient:127.0.0.1:{self.gcs_port}",
                "--serial2", "none"]

    def describe(self) -> str:
        return (f"ArduCopter SITL ({self.binary}) on the JSON backend: json udp {self.json_port}"
                f", companion {self.url}, gcs {self.gcs_url}, speedup {self.speedup:g}, "
                f"instance {self.instance}, run dir {self.workdir}")

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        binary = self.workdir / "arducopter"
        shutil.copy2(self.binary, binary)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [str(REPO), *filter(None, [env.get("PYTHONPATH")])])
        cmd = [sys.executable, "-m", "sitl", "--json-backend", "--json-port",
               str(self.json_port), "--seed", str(self.seed), "--truth-log",
               str(self.truth_log)]
        if self.scenario:
            cmd += ["--scenario", self.scenario]
        with self.backend_log.open("wb") as fh:
            self.backend = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT,
                                            cwd=self.workdir, env=env, preexec_fn=_nice)
        self._wait_for_log(self.backend, self.backend_log, "JSON backend for ArduPilot SITL",
                           30.0, "the JSON backend")
        with self.autopilot_log.open("wb") as fh:
            self.autopilot = subprocess.Popen(self.command(binary), stdout=fh,
                                              stderr=subprocess.STDOUT, cwd=self.workdir,
                                              preexec_fn=_nice)
        try:
            self.wait_ready()
        except BaseException:
            self.stop()
            raise

    def _wait_for_log(self, proc: subprocess.Popen[bytes], log: Path, text: str,
                      timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise HarnessError(f"{what} exited ({proc.returncode}):\n{_tail(log)}")
            if text in log.read_text(errors="replace"):
                return
            time.sleep(0.05)
        raise HarnessError(f"{what} did not start within {timeout:g} s:\n{_tail(log)}")

    def check_alive(self) -> None:
        for proc, log, what in ((self.backend, self.backend_log, "the JSON backend"),
                                (self.autopilot, self.autopilot_log, "ArduCopter SITL")):
            if proc is not None and proc.poll() is not None:
                raise HarnessError(f"{what} exited ({proc.returncode}):\n{_tail(log)}")

    def send_pilot_rc(self, throttle: int | None = None) -> None:
        """One packet to SITL's RC input: the values stay until the next packet. With
        `throttle` (RC3, us) that is the new stick, without it the last one; the other
        sticks stay centred and the mode switch in position 1. SIM_RC_FAIL cuts this input
        (ArduPilot's RC-loss simulation), which RC_CHANNELS_OVERRIDE would mask."""
        if throttle is not None:
            if not 800 <= throttle <= 2200:
                raise ValueError(f"RC3 throttle {throttle} us outside 800..2200")
            self.throttle_us = throttle
        rc = list(PILOT_RC)
        rc[2] = self.throttle_us
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(struct.pack(f"<{len(rc)}H", *rc),
                     ("127.0.0.1", RCIN_BASE_PORT + 10 * self.instance))

    def wait_ready(self) -> None:
        """HEARTBEAT from compid 1, the EKF's attitude and height solution, the pre-arm
        checks passing, and STABILIZE from the pilot's mode switch.

        The pre-arm wait matters with the arming checks on: ArduPilot wants its
        accelerometers (and gyros) to agree for 10 s without a break before it arms
        (AP_Arming::ins_accels_consistent), so an arm in the first ~20 s after boot is
        refused with "Arm: Accels inconsistent" although the samples are equal."""
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        deadline = time.monotonic() + self.boot_timeout_s
        conn = mavutil.mavlink_connection(self.url, source_system=1, source_component=191)
        try:
            self.send_pilot_rc()
            hb = None
            while hb is None:
                self._check_deadline(deadline, "a HEARTBEAT")
                m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if m is not None and m.get_srcComponent() == 1:
                    hb = m
            sysid = hb.get_srcSystem()
            last_ask = 0.0
            while True:
                self._check_deadline(deadline, "EKF attitude and height")
                now = time.monotonic()
                if now - last_ask > 2.0:
                    last_ask = now
                    conn.mav.command_long_send(sysid, 1, 511, 0, MSG_EKF_STATUS_REPORT,
                                               200_000, 0, 0, 0, 0, 0)
                m = conn.recv_match(type="EKF_STATUS_REPORT", blocking=True, timeout=0.5)
                if m is not None and m.flags & EKF_READY == EKF_READY \
                        and not m.flags & EKF_UNINITIALIZED:
                    break
            conn.mav.command_long_send(sysid, 1, 511, 0, MSG_EKF_STATUS_REPORT, 0, 0, 0, 0,
                                       0, 0)
            self._wait_prearm(conn, sysid, deadline)
            last_rc = 0.0
            while True:
                self._check_deadline(deadline, "STABILIZE from the RC mode switch")
                if time.monotonic() - last_rc > 1.0:
                    last_rc = time.monotonic()
                    self.send_pilot_rc()
                m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if m is not None and m.get_srcComponent() == 1 and m.custom_mode == 0:
                    break
        finally:
            conn.close()

    def _wait_prearm(self, conn: Any, sysid: int, deadline: float) -> None:
        if self._arming_check(conn, sysid, deadline) == 0:
            return  # no checks run, and ArduPilot then never sets the pre-arm health bit
        last_ask = 0.0
        while True:
            self._check_deadline(deadline, "pre-arm checks passing (SYS_STATUS)")
            now = time.monotonic()
            if now - last_ask > 2.0:
                last_ask = now
                conn.mav.command_long_send(sysid, 1, 511, 0, MSG_SYS_STATUS, 200_000, 0, 0,
                                           0, 0, 0)
            m = conn.recv_match(type="SYS_STATUS", blocking=True, timeout=0.5)
            if m is not None and m.onboard_control_sensors_health \
                    & MAV_SYS_STATUS_PREARM_CHECK:
                break
        # back to the stream rate the parameters give (interval 0 = default)
        conn.mav.command_long_send(sysid, 1, 511, 0, MSG_SYS_STATUS, 0, 0, 0, 0, 0, 0)

    def _arming_check(self, conn: Any, sysid: int, deadline: float) -> float:
        """ARMING_CHECK as the autopilot has it (an extra parameter file may set it)."""
        while True:
            self._check_deadline(deadline, "the ARMING_CHECK parameter")
            conn.mav.param_request_read_send(sysid, 1, b"ARMING_CHECK", -1)
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if m is not None and m.param_id == "ARMING_CHECK":
                return float(m.param_value)

    def _check_deadline(self, deadline: float, what: str) -> None:
        self.check_alive()
        if time.monotonic() > deadline:
            raise HarnessError(f"no {what} from ArduCopter SITL within "
                               f"{self.boot_timeout_s:g} s wall ({self.describe()}):\n"
                               f"{_tail(self.autopilot_log)}\n--- backend:\n"
                               f"{_tail(self.backend_log)}")

    def stop(self) -> None:
        """ArduPilot first (it would re-send servo packets to a missing backend), then the
        backend; SIGTERM, then SIGKILL after 10 s."""
        for proc in (self.autopilot, self.backend):
            if proc is None or proc.poll() is not None:
                continue
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)

    def __enter__(self) -> ArduPilotSitl:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


# --- running another suite against the harness --------------------------------------------
@dataclass(frozen=True)
class CaseResult:
    name: str  # the test's name within its module, with parameters: test_x[a]
    outcome: str  # passed | failed | error | skipped
    message: str = ""


def collect(suite: str, env: dict[str, str] | None = None,
            extra: list[str] | None = None) -> list[str]:
    """Test names (function[params]) that `pytest --collect-only` finds under `suite`."""
    r = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-n", "0",
                        "-p", "no:cacheprovider", suite, *(extra or [])],
                       cwd=REPO, env=_env(env), capture_output=True, text=True, timeout=300)
    names = [line.split("::", 1)[1] for line in r.stdout.splitlines() if "::" in line]
    if not names:
        raise HarnessError(f"collecting {suite} found nothing:\n{r.stdout}\n{r.stderr}")
    return names


def run_suite(suite: str, url: str, out_dir: Path, env: dict[str, str] | None = None,
              extra: list[str] | None = None, timeout_s: float = 3600) -> dict[str, CaseResult]:
    """Run `pytest suite` in a subprocess with BIMPPI_AUTOPILOT_URL=url; results by name."""
    import xml.etree.ElementTree as ET

    name = suite.strip("/").replace("/", "_")
    xml = out_dir / f"{name}.xml"
    out = out_dir / f"{name}.out"
    e = {"BIMPPI_AUTOPILOT_URL": url, **(env or {})}
    with out.open("w") as fh:
        # -n 0: one process, in order (the suite flies the one autopilot at `url`)
        r = subprocess.run([sys.executable, "-m", "pytest", "-n", "0", "-p",
                            "no:cacheprovider", "-rA", "-o", "junit_family=xunit1",
                            f"--junitxml={xml}", suite,
                            *(extra or [])],
                           cwd=REPO, env=_env(e), stdout=fh, stderr=subprocess.STDOUT,
                           timeout=timeout_s)
    if not xml.is_file():
        raise HarnessError(f"pytest {suite} wrote no results (exit {r.returncode}):\n"
                           f"{_tail(out)}")
    results: dict[str, CaseResult] = {}
    for case in ET.parse(xml).getroot().iter("testcase"):
        n = case.get("name", "?")
        outcome, message = "passed", ""
        for tag in ("failure", "error", "skipped"):
            el = case.find(tag)
            if el is not None:
                outcome = "failed" if tag == "failure" else tag
                message = (el.get("message") or "") + "\n" + (el.text or "")
                break
        results[n] = CaseResult(n, outcome, message.strip())
    return results


def report_case(name: str, results: dict[str, CaseResult], workdir: Path,
                known: str | None = None) -> None:
    """Turn one recorded result of a re-run suite into this test's outcome: pass, skip,
    fail, or xfail when `known` names an accepted difference."""
    import pytest

    r = results.get(name)
    if r is None:
        pytest.fail(f"{name} did not run (see {workdir})")
    if r.outcome == "skipped":
        pytest.skip(r.message)
    if r.outcome != "passed":
        if known:
            pytest.xfail(f"known: {known}")
        pytest.fail(f"{r.outcome} on ArduCopter SITL:\n{r.message[-3000:]}", pytrace=False)


def _env(extra: dict[str, str] | None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    env.update(extra or {})
    return env
