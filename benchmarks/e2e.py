"""End to end on loopback: the companion flying the SITL vehicle in INSPECT, and the bare
pymavlink echo (benchmarks/echo.py) answering the same SITL, each behind the timestamping
proxy (benchmarks/probe.py), at one ATTITUDE rate. Figures only, never asserts.

    python benchmarks/e2e.py [--rates 50 100 200 400] [--seconds S] [--share F]
                             [--companion-config YAML | --together] [--vehicle-config NAME]

Per run: latency ATTITUDE -> frame (p50, p99, max), samples unanswered (skipped), the
answerer's CPU (% of one core and us per answered sample), frame gaps, and the autopilot's
HOLDs during the window. --share F puts the answerer under a CPU quota of F of one core
(benchmarks/quota.py), as a stand-in for a slower computer. --companion-config gives the
companion a settings file, e.g. with the `host:` levers (docs/install.md); with it, the
default companion runs too, beside it in the same run, as the baseline. --together runs
the companion's stack and the echo's at once and measures both over the same window (by
default one runs after the other). --vehicle-config flies the companion with another
shipped vehicle configuration (e.g. adaptive: the load estimator runs every sample).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from probe import Probe
from quota import CpuQuota

from bimppi_link.config import SHIPPED
from bimppi_link.harness import AUTOPILOT, NODE, Session
from bimppi_link.processes import (
    Proc,
    child_env,
    free_udp_port,
    loopback,
    node_args,
    spawn,
    start_sitl,
)
from bimppi_link.protocol import MAV_RESULT_ACCEPTED, TEXT_STREAM_LOST, Regime

ECHO = Path(__file__).with_name("echo.py")
INSTRUMENTED_NODE = Path(__file__).with_name("instrumented_node.py")
SETTLE_S = 1.5  # after the stream starts: the rate request and the ramp-in are done


def _with_quota(pid: int, share: float | None) -> CpuQuota | None:
    return CpuQuota(pid, share).start() if share is not None else None


class StallLoggingSession(Session):
    """A Session whose companion runs under benchmarks/instrumented_node.py: every span
    slower than `threshold_ms` is a JSON line in `stall_log`."""

    def __init__(self, out: Path, stall_log: Path, threshold_ms: float,
                 slow_disk_ms: float | None = None, **kw: Any) -> None:
        self.stall_log = stall_log  # start_node reads these three
        self.threshold_ms = threshold_ms
        self.slow_disk_ms = slow_disk_ms
        super().__init__(out, **kw)

    def start_node(self, name: str = "companion") -> Proc:
        args = node_args(autopilot_url=self.autopilot_url, gcs_port=self.node_gcs_port,
                         log_dir=self.log_dir, **self.node_args)
        if args[:3] != ["-m", "bimppi_link", "link"]:
            raise RuntimeError(f"unexpected companion command line {args[:3]}: the "
                               "instrumented node replaces '-m bimppi_link'")
        slow = [] if self.slow_disk_ms is None else ["--slow-disk", f"{self.slow_disk_ms:g}"]
        return spawn(name, [str(INSTRUMENTED_NODE), str(self.stall_log),
                            f"{self.threshold_ms:g}", *slow, *args[2:]], self.out)


def session(out: Path, rate_hz: float, link: Any, stall_log: Path | None,
            threshold_ms: float, companion_config: Path | None = None,
            slow_disk_ms: float | None = None, vehicle_config: str = "tuned") -> Session:
    kw: dict[str, Any] = {"scenario": None, "seed": 1, "speedup": 1.0,
                          "vehicle_config": vehicle_config, "autopilot_link": link,
                          "node_extra": ["--attitude-hz", f"{rate_hz:g}"],
                          "companion_config": companion_config}
    if stall_log is None:
        return Session(out, **kw)
    return StallLoggingSession(out, stall_log, threshold_ms, slow_disk_ms, **kw)


def pi_scheduling(fifo: int, tmp: Path) -> Path:
    """A companion settings file asking for SCHED_FIFO `fifo` (the product's own
    host.realtime_priority lever, link/host.py): the deployed unit's scheduling."""
    path = tmp / "fifo-companion.yaml"
    path.write_text(f"host:\n  realtime_priority: {fifo}\n", encoding="utf-8")
    return path


def autopilot_at_fifo(pids: list[int], fifo: int) -> None:
    """The SITL (the autopilot) and the probe one above the companion, as ArduPilot's main
    loop runs above it at SCHED_FIFO on a Linux board."""
    for pid in pids:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(fifo + 1))


Measure = Callable[[float], dict[str, Any]]  # seconds -> the answerer's row


def companion(rate_hz: float, seconds: float, share: float | None = None,
              out: Path | None = None, stall_log: Path | None = None,
              threshold_ms: float = 5.0, companion_config: Path | None = None,
              fifo: int | None = None, slow_disk_ms: float | None = None,
              vehicle_config: str = "tuned") -> dict[str, Any]:
    """The companion in regime I on the pipe top (seed 1; `vehicle_config`, the tuned
    configuration by default, is the companion's: the SITL vehicle is the same); with
    `stall_log`, under the stall monitor (benchmarks/instrumented_node.py); with `fifo`,
    at SCHED_FIFO `fifo` and the SITL and the probe at `fifo` + 1 (needs root or
    RLIMIT_RTPRIO); with `slow_disk_ms` (and `stall_log`), on a disk whose renames, fsyncs
    and free-space checks each wait that long (instrumented_node.py --slow-disk)."""
    with companion_ready(rate_hz, share, out, stall_log, threshold_ms, companion_config,
                         fifo, slow_disk_ms, vehicle_config) as measure:
        return measure(seconds)


@contextlib.contextmanager
def companion_ready(rate_hz: float, share: float | None = None, out: Path | None = None,
                    stall_log: Path | None = None, threshold_ms: float = 5.0,
                    companion_config: Path | None = None, fifo: int | None = None,
                    slow_disk_ms: float | None = None, vehicle_config: str = "tuned"
                    ) -> Iterator[Measure]:
    """The companion of `companion()` up, armed, in I and settled: yields its measurement
    (a row with "error" if it never got there), then takes it all down."""
    with tempfile.TemporaryDirectory(prefix="bimppi-e2e-") as tmp:
        where = out or Path(tmp)
        probes: list[Probe] = []

        def link(ap_port: int) -> int:
            probes.append(Probe(ap_port))
            return probes[-1].port

        if fifo is not None:
            companion_config = pi_scheduling(fifo, Path(tmp))
        s = session(where / "run", rate_hz, link, stall_log, threshold_ms, companion_config,
                    slow_disk_ms, vehicle_config)
        if fifo is not None:
            assert s.sitl is not None
            autopilot_at_fifo([s.sitl.popen.pid, *(p.pid for p in probes)], fifo)
        quota = None
        try:
            why = _into_inspection(s)
            if why is not None:
                yield lambda _seconds: {"error": why}
                return
            time.sleep(SETTLE_S)
            pid = s.node.popen.pid
            quota = _with_quota(pid, share)

            def measure(seconds: float) -> dict[str, Any]:
                since = time.monotonic()
                counters0 = dict(s.gcs.seen.ap_counters)
                row = probes[0].measure(seconds, pid)
                # The window only: at its end the probe stops forwarding, and 100 ms later
                # the autopilot HOLDs (the teardown, not the run; a 30-minute summary takes
                # longer).
                until = since + row["seconds"]
                row["holds"] = sum(1 for t in s.gcs.texts(AUTOPILOT, since, until)
                                   if t.startswith(TEXT_STREAM_LOST))
                # What the autopilot said and counted meanwhile: why a HOLD came, if one did.
                row["autopilot_texts"] = s.gcs.texts(AUTOPILOT, since, until)[:50]
                row["companion_texts"] = s.gcs.texts(NODE, since, until)[:50]
                row["autopilot_counter_changes"] = {
                    k: v - counters0.get(k, 0) for k, v in s.gcs.seen.ap_counters.items()
                    if v != counters0.get(k, 0)}
                return row

            yield measure
        finally:
            if quota is not None:
                quota.stop()
            for p in probes:
                p.close()
            s.close()


def _into_inspection(s: Session) -> str | None:
    """Up, armed and streaming in I; None, or why not."""
    if not s.wait_node_up(30):
        return "the companion did not come up: " + s.node.tail()
    ok, why = s.arm()
    if not ok:
        return why
    result, why = s.request_regime(Regime.I, timeout=20)
    if result != MAV_RESULT_ACCEPTED or not s.wait_regime(Regime.I, 10):
        return f"I refused: {why}"
    return None


def echo(rate_hz: float, seconds: float, share: float | None = None) -> dict[str, Any]:
    """The bare pymavlink echo answering the SITL (on the pipe, not in INSPECT: the SITL
    streams ATTITUDE the same and ignores the frames' effect; only the timing counts)."""
    with echo_ready(rate_hz, share) as measure:
        return measure(seconds)


@contextlib.contextmanager
def echo_ready(rate_hz: float, share: float | None = None) -> Iterator[Measure]:
    """The echo of `echo()` up, with its own SITL and proxy: yields its measurement."""
    with tempfile.TemporaryDirectory(prefix="bimppi-echo-") as tmp:
        out = Path(tmp)
        ap_port = free_udp_port()
        sitl = start_sitl(out, port=ap_port, gcs_port=free_udp_port(), scenario=None, seed=1,
                          speedup=1.0)
        probe = Probe(ap_port)
        cmd = [sys.executable, str(ECHO), "--autopilot", loopback("udpout", probe.port),
               "--attitude-hz", f"{rate_hz:g}"]
        proc = subprocess.Popen(cmd, env=child_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        quota = None
        try:
            time.sleep(SETTLE_S + 1.0)  # the SITL up, the stream requested
            quota = _with_quota(proc.pid, share)
            yield lambda seconds: probe.measure(seconds, proc.pid)
        finally:
            if quota is not None:
                quota.stop()
            proc.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(5)
            probe.close()
            sitl.stop()


RATIO_KEYS = ("p50_ms", "p99_ms", "cpu_pct", "cpu_us_per_answer")  # companion ÷ echo


def _ratios(a: dict[str, Any], b: dict[str, Any]) -> dict[str, float]:
    return {key: a[key] / b[key] for key in RATIO_KEYS if key in a and key in b and b[key]}


def side_by_side(rate_hz: float, seconds: float, share: float | None = None,
                 companion_config: Path | None = None, vehicle_config: str = "tuned"
                 ) -> dict[str, Any]:
    c = companion(rate_hz, seconds, share, vehicle_config=vehicle_config)
    e = echo(rate_hz, seconds, share)
    row = {"rate_hz": rate_hz, "companion": c, "echo": e, "ratio": _ratios(c, e)}
    if companion_config is not None:
        configured = companion(rate_hz, seconds, share, companion_config=companion_config,
                               vehicle_config=vehicle_config)
        row["configured"] = configured
        row["ratio_configured"] = _ratios(configured, e)
    return row


def together(rate_hz: float, seconds: float, share: float | None = None,
             vehicle_config: str = "tuned") -> dict[str, Any]:
    """The companion and the echo measured over the same window, each with its own SITL
    and proxy. One after the other (side_by_side), the host's changes of speed between the
    two windows go into their ratio; here they reach both alike. The two stacks share the
    cores, so each also loads the other: the absolute figures are not side_by_side's."""
    with companion_ready(rate_hz, share, vehicle_config=vehicle_config) as companion_measure, \
            echo_ready(rate_hz, share) as echo_measure:
        rows: dict[str, dict[str, Any]] = {}

        def measure_echo() -> None:
            rows["echo"] = echo_measure(seconds)

        thread = threading.Thread(target=measure_echo, name="echo window")
        thread.start()
        c = companion_measure(seconds)
        thread.join()
    e = rows.get("echo", {"error": "the echo's measurement did not finish"})
    return {"rate_hz": rate_hz, "companion": c, "echo": e, "ratio": _ratios(c, e),
            "together": True}


def line(name: str, r: dict[str, Any]) -> str:
    if "error" in r:
        return f"  {name:9} ERROR {r['error']}"
    return (f"  {name:9} p50 {r['p50_ms']:6.2f} ms  p99 {r['p99_ms']:6.2f}  max "
            f"{r['max_ms']:7.2f}  skipped {r['skipped']:5d} of {r['attitudes']:6d} "
            f"({r['skipped_pct']:4.1f} %; sent bunched {r['attitudes_bunched']})  cpu "
            f"{r.get('cpu_pct', float('nan')):5.1f} % "
            f"({r.get('cpu_us_per_answer', float('nan')):5.0f} us/answer, "
            f"{r.get('cpu_kernel_us_per_answer', float('nan')):3.0f} in the kernel)  longest gap "
            f"{r['longest_gap_ms']:6.1f} ms" + (f"  HOLDs {r['holds']}" if "holds" in r
                                                else ""))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rates", type=float, nargs="+", default=[50, 100, 200, 400])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--share", type=float, default=None, help="CPU quota, share of one core")
    p.add_argument("--companion-config", type=Path, default=None, metavar="YAML",
                   help="also run the companion with these settings (e.g. host: levers)")
    p.add_argument("--together", action="store_true",
                   help="measure the companion and the echo over the same window")
    p.add_argument("--vehicle-config", default="tuned", choices=sorted(SHIPPED),
                   help="the companion's shipped vehicle configuration (default tuned)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    if args.together and args.companion_config is not None:
        p.error("--together measures the default companion only: drop --companion-config")
    rows = []
    for rate in args.rates:
        r = together(rate, args.seconds, args.share, args.vehicle_config) if args.together \
            else side_by_side(rate, args.seconds, args.share, args.companion_config,
                              args.vehicle_config)
        rows.append(r)
        print(f"{rate:g} Hz, {args.seconds:g} s" + (f", CPU quota {args.share:g}"
                                                     if args.share else "")
              + (f", the {args.vehicle_config} configuration"
                 if args.vehicle_config != "tuned" else "")
              + (", both in the same window" if args.together else ""), flush=True)
        print(line("companion", r["companion"]))
        print(line("echo", r["echo"]))
        print("  ratio    " + "  ".join(f"{k} {v:.2f}x" for k, v in r["ratio"].items()),
              flush=True)
        if "configured" in r:
            print(line("with YAML", r["configured"]))
            print("  ratio    " + "  ".join(f"{k} {v:.2f}x"
                                            for k, v in r["ratio_configured"].items()),
                  flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
