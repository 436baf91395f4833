"""The end-to-end harness: the SITL vehicle and the companion as processes, and a ground
station watching both over loopback UDP. `bimppi demo` runs on it, and so do tests/e2e,
tests/faults and the benchmarks.

The ground station is the project's own (`bimppi_link.gcs`): its connection, its commands
and its STATUSTEXT reassembly. What it adds is a background reader that keeps what it saw
(`Seen`) for the waits of a scripted operator.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .events import Guard, guard_of_refusal
from .gcs.commands import Command, TextAssembler, Verdict, mode_command, plan_command
from .gcs.connection import GcsConnection
from .gcs.job_upload import UploadTracker
from .gcs.job_upload import send as send_upload
from .processes import Proc, free_udp_port, loopback, start_node, start_sitl
from .protocol import (
    AUTOPILOT_COMPID,
    COMPANION_COMPID,
    DEFAULT_GCS_SYSID,
    DEFAULT_SYSID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MSG_ATTITUDE,
    PlanKind,
    Regime,
)

NODE, AUTOPILOT = "node", "ap"  # the two links, and who a text came from
TARGET_COMPID = {NODE: COMPANION_COMPID, AUTOPILOT: AUTOPILOT_COMPID}
IDLE_SLEEP_S = 0.002  # the reader's pause when neither link had anything
POLL_S = 0.02  # how often the waits look again
ACK_POLL_S = 0.01
TEXT_AFTER_ACK_S = 0.05  # a refusal's STATUSTEXT follows its COMMAND_ACK
RETRY_PAUSE_S = 0.2
# What this ground station reads of the autopilot's ATTITUDE is its clock (`Seen.sim_t`).
# It asks for that rate on its own link, as MAVProxy's `streamrate` does: the autopilot's
# default (the companion's 200 Hz) cost the lock-step flights half their wall time, the
# reader parsing it and the SITL sending it.
AP_ATTITUDE_HZ = 50.0
RATE_REQUEST_PAUSE_S = 1.0  # wall: at most one request a second (lost, or a restart)
# Refusals that pass on their own: `until_accepted` repeats the command while the
# companion's refusal names one of these guards.
PASSING_GUARDS = frozenset({Guard.BUSY, Guard.STATIC, Guard.COLLECTIVE, Guard.CONTACT,
                            Guard.FRESH, Guard.END, Guard.AUTOPILOT, Guard.ARMED,
                            Guard.ECHO})


def echo_print(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def raw_command(command: int, *params: float) -> Command:
    """A COMMAND_LONG by number, for tests that send what no ground-station verb sends."""
    padded = [float(p) for p in params] + [0.0] * (7 - len(params))
    return Command(f"command {command}", command, tuple(padded))  # type: ignore[arg-type]


def arm_command(arm: bool = True) -> Command:
    return raw_command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)


@dataclass
class Seen:
    node_regime: int | None = None
    node_hb_wall: float = 0.0
    ap_mode: int | None = None
    ap_armed: bool = False
    ap_hb_wall: float = 0.0
    texts: list[tuple[float, str, str]] = field(default_factory=list)  # (wall, who, text)
    acks: list[Any] = field(default_factory=list)  # (link, COMMAND_ACK)
    named: dict[str, float] = field(default_factory=dict)  # the companion's NAMED_VALUE_FLOAT
    ap_counters: dict[str, int] = field(default_factory=dict)  # the autopilot's _INT
    sim_t: float | None = None  # the autopilot's clock (s): its newest ATTITUDE
    # (sim_t when it arrived, who, text): the texts on the logs' clock, for the figures.
    timeline: list[tuple[float | None, str, str]] = field(default_factory=list)


class GroundStation:
    """The project's ground station on the companion's GCS link and (if given) on the
    autopilot's GCS link, with a reader thread that records what it sees."""

    def __init__(self, node_gcs_port: int, ap_gcs_port: int | None,
                 sysid: int = DEFAULT_SYSID, gcs_sysid: int = DEFAULT_GCS_SYSID,
                 key: bytes | None = None) -> None:
        self.sysid = sysid  # the vehicle's, learnt from the autopilot's HEARTBEAT
        self.links: dict[str, GcsConnection] = {
            NODE: GcsConnection(loopback("udpout", node_gcs_port), gcs_sysid, key)}
        if ap_gcs_port is not None:
            self.links[AUTOPILOT] = GcsConnection(loopback("udpout", ap_gcs_port), gcs_sysid)
        self.seen = Seen()
        self._texts = TextAssembler()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.echo = echo_print if os.environ.get("BIMPPI_DEMO_VERBOSE") else None
        self._upload: UploadTracker | None = None  # a job upload the reader feeds
        self._attitude_ms: int | None = None  # the newest ATTITUDE's time_boot_ms
        self._rate_asked = -1e9  # wall time of the last ATTITUDE rate request
        self._thread = threading.Thread(target=self._run, daemon=True, name="gcs")
        self._thread.start()

    @property
    def has_autopilot_link(self) -> bool:
        return AUTOPILOT in self.links

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        for link in self.links.values():
            link.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            got = False
            for who, link in self.links.items():
                link.heartbeat_if_due()
                while (m := _next_message(link)) is not None:
                    got = True
                    self._on(who, m)
            if not got:
                time.sleep(IDLE_SLEEP_S)

    def _on(self, who: str, m: Any) -> None:
        kind = m.get_type()
        comp = m.get_srcComponent()
        with self._lock:
            if self._upload is not None and who == NODE:
                send_upload(self.links[NODE].conn.mav, self.sysid,
                            self._upload.feed(m, time.monotonic()))
            s = self.seen
            if kind == "HEARTBEAT":
                if comp == COMPANION_COMPID:
                    s.node_regime, s.node_hb_wall = int(m.custom_mode), time.monotonic()
                elif comp == AUTOPILOT_COMPID and who == AUTOPILOT:
                    s.ap_mode = int(m.custom_mode)
                    s.ap_armed = bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
                    s.ap_hb_wall = time.monotonic()
                    self.sysid = m.get_srcSystem()
            elif kind == "STATUSTEXT":
                text = self._texts.push_msg(m)
                if text is None:
                    return  # more chunks to come
                source = NODE if comp == COMPANION_COMPID else AUTOPILOT
                s.texts.append((time.monotonic(), source, text))
                s.timeline.append((s.sim_t, source, text))
                if self.echo:
                    self.echo(f"  [{source}] {text}")
            elif kind == "ATTITUDE" and who == AUTOPILOT:
                s.sim_t = m.time_boot_ms / 1000.0
                self._keep_attitude_rate(m)
            elif kind == "COMMAND_ACK":
                s.acks.append((who, m))
            elif kind == "NAMED_VALUE_FLOAT" and comp == COMPANION_COMPID:
                s.named[str(m.name)] = float(m.value)
            elif kind == "NAMED_VALUE_INT" and comp == AUTOPILOT_COMPID:
                s.ap_counters[str(m.name)] = int(m.value)

    def _keep_attitude_rate(self, m: Any) -> None:
        """Ask for AP_ATTITUDE_HZ while ATTITUDE comes faster (first contact, a lost
        request, an autopilot restart back at its default)."""
        last, self._attitude_ms = self._attitude_ms, m.time_boot_ms
        now = time.monotonic()
        if last is None or not 0 <= m.time_boot_ms - last < 500 / AP_ATTITUDE_HZ \
                or now - self._rate_asked < RATE_REQUEST_PAUSE_S:
            return
        self._rate_asked = now
        self.links[AUTOPILOT].conn.mav.command_long_send(
            m.get_srcSystem(), AUTOPILOT_COMPID, MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            MSG_ATTITUDE, 1e6 / AP_ATTITUDE_HZ, 0, 0, 0, 0, 0)

    def upload_job(self, job: Any, timeout: float) -> Verdict | None:
        """`job` (a job.JobFile) to the companion by the mission protocol, as `bimppi gcs
        job load` sends it; the reader thread feeds the upload every message of the link.
        The companion's verdict, None if it had none within `timeout` (wall s)."""
        link = self.links[NODE]
        tracker = UploadTracker(job, self.sysid, link.sysid, require_signed=link.signing)
        with self._lock:
            self._upload = tracker
            send_upload(link.conn.mav, self.sysid, tracker.start(time.monotonic()))
        end = time.monotonic() + timeout
        try:
            while tracker.verdict is None and time.monotonic() < end:
                time.sleep(IDLE_SLEEP_S)
                with self._lock:
                    send_upload(link.conn.mav, self.sysid, tracker.poll(time.monotonic()))
        finally:
            with self._lock:
                self._upload = None
        return tracker.verdict

    def texts(self, who: str | None = None, since: float = 0.0,
              until: float = float("inf")) -> list[str]:
        """The texts from `who` (None: both) that arrived within [since, until] (wall)."""
        with self._lock:
            return [text for wall, w, text in self.seen.texts
                    if since <= wall <= until and (who is None or w == who)]

    def command(self, target: str, command: int | Command, *params: float,
                timeout: float = 2.0, retries: int = 3) -> tuple[int | None, list[str]]:
        """Send a command to 'node' (S,191) or 'ap' (S,1): (result or None, new texts).
        `command` is a ground-station Command, or a command number and its params."""
        cmd = command if isinstance(command, Command) else raw_command(command, *params)
        conn = self.links[target].conn
        start = time.monotonic()
        for attempt in range(retries):
            with self._lock:
                n_acks = len(self.seen.acks)
            conn.mav.command_long_send(self.sysid, TARGET_COMPID[target], cmd.command,
                                       attempt, *cmd.params)
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                with self._lock:
                    new = [m for w, m in self.seen.acks[n_acks:] if w == target
                           and m.command == cmd.command]
                if new:
                    time.sleep(TEXT_AFTER_ACK_S)
                    return int(new[0].result), self.texts(since=start)
                time.sleep(ACK_POLL_S)
        return None, self.texts(since=start)

    def wait(self, cond: Callable[[Seen], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if cond(self.seen):
                    return True
            time.sleep(POLL_S)
        return False

    def wait_text(self, who: str, needle: str, timeout: float, since: float = 0.0) -> str | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for text in self.texts(who, since):
                if needle in text:
                    return text
            time.sleep(POLL_S)
        return None

    def _until_sim(self, sim_s: float, wall_cap_s: float,
                   found: Callable[[], str | None]) -> tuple[str | None, bool]:
        """Poll `found` until it gives something or `sim_s` of the autopilot's clock (its
        ATTITUDE) have passed: (what it gave, whether that time passed). `wall_cap_s` only
        stops a hung run (then neither)."""
        end_wall = time.monotonic() + wall_cap_s
        start_sim: float | None = None
        while time.monotonic() < end_wall:
            got = found()
            if got is not None:
                return got, False
            with self._lock:
                now_sim = self.seen.sim_t
            if now_sim is not None:
                if start_sim is None:
                    start_sim = now_sim
                elif now_sim - start_sim >= sim_s:
                    return None, True
            time.sleep(POLL_S)
        return None, False

    def wait_text_sim(self, who: str, needle: str, sim_s: float, since: float = 0.0,
                      wall_cap_s: float = 600.0) -> str | None:
        """As wait_text, but the wait is `sim_s` of the autopilot's clock (its ATTITUDE):
        in lock-step a loaded machine slows the simulation, not the wall clock, so a wall
        bound would fail with the host's load. `wall_cap_s` only stops a hung run."""
        return self._until_sim(sim_s, wall_cap_s, lambda: next(
            (text for text in self.texts(who, since) if needle in text), None))[0]

    def sleep_sim(self, sim_s: float, wall_cap_s: float = 120.0) -> bool:
        """Until `sim_s` of the autopilot's clock (its ATTITUDE) have passed: a pause that
        means the same flight at any pace (in lock-step the CPU sets it). False when the
        clock did not advance that far within `wall_cap_s` (a stopped vehicle)."""
        return self._until_sim(sim_s, wall_cap_s, lambda: None)[1]

    def until_accepted(self, command: int | Command, *params: float, timeout: float,
                       retry_guards: frozenset[Guard] = PASSING_GUARDS
                       ) -> tuple[int | None, str]:
        """Repeat a companion command while it is refused for a passing reason:
        (the last result, '' or the last refusal's text)."""
        end = time.monotonic() + timeout
        last = ""
        result: int | None = None
        while time.monotonic() < end:
            result, texts = self.command(NODE, command, *params)
            if result == MAV_RESULT_ACCEPTED:
                return result, ""
            last = texts[-1] if texts else f"result {result}"
            if not (result in (None, MAV_RESULT_TEMPORARILY_REJECTED)
                    or guard_of_refusal(last) in retry_guards):
                return result, last
            time.sleep(RETRY_PAUSE_S)
        return result, last


def _next_message(link: GcsConnection) -> Any | None:
    """What the link has now, without waiting (None: nothing, or a datagram it could not
    read, which its input counts record)."""
    try:
        return link.conn.recv_msg()
    except Exception:  # a bad datagram must not end the reader
        return None


def _absolute(path: Any) -> Any:
    """Children run in the output folder: hand them absolute paths (shipped names such as
    'paper' are not files and pass unchanged)."""
    if path is None:
        return None
    p = Path(path)
    return str(p.resolve()) if p.exists() else path


WALL_SLACK_FACTOR = 2.0  # a loaded machine runs the SITL slower than its speedup
WALL_SLACK_S = 5.0


class Session:
    """SITL + companion + ground station, for the demo and the e2e tests."""

    def __init__(self, out: Path, *, scenario: str | Path | None, seed: int, speedup: float,
                 vehicle_config: str | None = None, controller: str | None = None,
                 companion_config: str | None = None, sitl_config: Path | None = None,
                 node_extra: list[str] | None = None, autopilot_url: str | None = None,
                 start_sitl_process: bool = True,
                 autopilot_link: Callable[[int], int] | None = None,
                 lockstep_s: float | None = None) -> None:
        self.out = out
        self.lockstep_s = lockstep_s
        out.mkdir(parents=True, exist_ok=True)
        self.speedup = speedup
        self.ap_port = free_udp_port()
        self.ap_gcs_port: int | None = free_udp_port()
        self.node_gcs_port = free_udp_port()
        self.truth = out / "truth.csv"
        self.log_dir = out / "companion"
        self.seed = seed
        self.scenario = _absolute(scenario)
        self.sitl_config = _absolute(sitl_config)
        self.sitl: Proc | None = None
        self.external = autopilot_url is not None
        if start_sitl_process and not self.external:
            self.sitl = self.start_sitl()
        else:
            self.ap_gcs_port = None
        # Something between the companion and the SITL (tests/faults: an impairing proxy):
        # given the SITL's companion port, it returns the port the companion talks to.
        node_port = autopilot_link(self.ap_port) if autopilot_link else self.ap_port
        self.autopilot_url = autopilot_url or loopback("udpout", node_port)
        self.node_args = {"vehicle_config": _absolute(vehicle_config), "controller": controller,
                          "companion_config": _absolute(companion_config), "extra": node_extra}
        self.node = self.start_node()
        self.gcs = GroundStation(self.node_gcs_port, self.ap_gcs_port)

    def start_sitl(self, name: str = "sitl") -> Proc:
        truth = self.truth if name == "sitl" else self.out / f"truth-{name}.csv"
        return start_sitl(self.out, name=name, port=self.ap_port,
                          gcs_port=self.ap_gcs_port or 0, scenario=self.scenario,
                          seed=self.seed, speedup=self.speedup, truth_log=truth,
                          config=self.sitl_config, lockstep_s=self.lockstep_s)

    def start_node(self, name: str = "companion") -> Proc:
        return start_node(self.out, name=name, autopilot_url=self.autopilot_url,
                          gcs_port=self.node_gcs_port, log_dir=self.log_dir, **self.node_args)

    def wall(self, sim_s: float) -> float:
        """Wall seconds for `sim_s` simulated seconds, with slack for a loaded machine.
        In lock-step the speedup is only a cap: the CPU sets the pace (a loaded host slows
        simulated time), so the budget is that of real time, which the slowest lock-step
        run here keeps above."""
        pace = min(self.speedup, 1.0) if self.lockstep_s is not None else self.speedup
        return sim_s / pace * WALL_SLACK_FACTOR + WALL_SLACK_S

    def close(self) -> None:
        self.gcs.close()
        self.node.stop()
        if self.sitl is not None:
            self.sitl.stop()

    def wait_node_up(self, timeout: float = 20.0) -> bool:
        return self.gcs.wait(lambda s: s.node_regime is not None or not self.node.alive(),
                             timeout) and self.node.alive()

    def arm(self, timeout: float = 20.0) -> tuple[bool, str]:
        if not self.gcs.has_autopilot_link:
            return True, "external autopilot: arm it yourself"
        if not self.gcs.wait(lambda s: s.ap_mode is not None, timeout):
            return False, "no HEARTBEAT from the SITL's GCS link"
        if self.gcs.seen.ap_armed:
            return True, ""
        result, texts = self.gcs.command(AUTOPILOT, arm_command())
        ok = result == MAV_RESULT_ACCEPTED and self.gcs.wait(lambda s: s.ap_armed, 5.0)
        return ok, "" if ok else f"arming refused: {texts[-1] if texts else result}"

    def request_regime(self, regime: Regime, timeout: float) -> tuple[int | None, str]:
        return self.gcs.until_accepted(mode_command(regime), timeout=timeout)

    def start_plan(self, kind: int, rate_deg_s: float, direction: int = 1) -> tuple[bool, str]:
        """Companion up, arm, I, then the plan, each waited for as the tests do: (ok, why)."""
        if not self.wait_node_up():
            return False, f"no companion: {self.node.tail()}"
        ok, why = self.arm()
        if not ok:
            return False, why
        result, why = self.request_regime(Regime.I, timeout=self.wall(20))
        if result != MAV_RESULT_ACCEPTED:
            return False, f"I refused: {why}"
        result, why = self.gcs.until_accepted(plan_command(PlanKind(kind), rate_deg_s,
                                                           direction), timeout=self.wall(15))
        return result == MAV_RESULT_ACCEPTED, why

    def wait_regime(self, regime: Regime, timeout: float) -> bool:
        return self.gcs.wait(lambda s: s.node_regime == int(regime), timeout)


@contextlib.contextmanager
def session(out: Path, **kw: Any) -> Iterator[Session]:
    s = Session(out, **kw)
    try:
        yield s
    finally:
        s.close()
