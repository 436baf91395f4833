"""The companion flying the SITL vehicle in INSPECT at 400 Hz attitude for N minutes (real
time, loopback): the histogram of gaps between its frames, the longest gap, the autopilot's
HOLDs, samples skipped, latency and memory. Figures only, never asserts.

    python benchmarks/gaps.py [--minutes 30] [--json out.json] [--fifo PRIO]
                              [--stalls MS [--slow-disk MS]]

The goal (issue 16): longest gap <= 20 ms and no HOLD over 30 minutes on an idle machine.
A frame gap is what the autopilot sees; INSP_TMO_MS without a frame makes it HOLD.
--fifo PRIO runs it as deployed on the Pi: the companion at SCHED_FIFO PRIO through its own
`host.realtime_priority` (the systemd unit uses 20), the SITL standing for ArduPilot one
above it (ArduPilot's main loop runs at SCHED_FIFO on Linux boards); needs root or
RLIMIT_RTPRIO. Other processes on the machine then load it without preempting the loop.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import e2e
import probe

STEAL_POLL_S = 0.05  # how often the host's steal time is read
JIFFY_MS = 1000.0 / os.sysconf("SC_CLK_TCK")


def steal_jiffies() -> int:
    """The machine's steal time so far (all CPUs, /proc/stat): time a virtual machine's
    CPUs were ready to run while the hypervisor ran something else."""
    with open("/proc/stat", encoding="ascii") as fh:
        fields = fh.readline().split()
    return int(fields[8]) if len(fields) > 8 else 0


class StealSampler:
    """Reads the host's steal time every STEAL_POLL_S in a thread: (time, ms stolen since
    the read before) for every read where some was."""

    def __init__(self) -> None:
        self.steals: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="steal")

    def __enter__(self) -> StealSampler:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join(1.0)

    def _run(self) -> None:
        last = steal_jiffies()
        while not self._stop.wait(STEAL_POLL_S):
            now, t = steal_jiffies(), time.perf_counter()
            if now > last:
                self.steals.append((t, (now - last) * JIFFY_MS))
            last = now


def steal_during_gaps(long_gaps: list[list[float]], steals: list[tuple[float, float]],
                      slack_s: float = STEAL_POLL_S) -> list[dict[str, float]]:
    """Each long frame gap (end, ms) with the steal read within it (widened by one poll on
    each side: a read notes what was stolen since the read before)."""
    out = []
    for end, gap_ms in long_gaps:
        start = end - gap_ms / 1e3
        stolen = sum(ms for t, ms in steals if start - slack_s <= t <= end + slack_s)
        out.append({"end_s": end, "gap_ms": gap_ms, "steal_ms": stolen})
    return out


def stall_summary(path: Path) -> dict[str, Any]:
    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() \
        else []
    by_cause = collections.Counter(f"{r['span']}: {r['cause']}" for r in rows)
    return {"count": len(rows), "by_cause": dict(by_cause.most_common()),
            "longest": sorted(rows, key=lambda r: -r["wall_ms"])[:5]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--rate", type=float, default=400.0)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--stalls", type=float, default=None, metavar="MS",
                   help="run the companion under the stall monitor: every sample or periodic "
                        "round slower than MS, with its cause")
    p.add_argument("--slow-disk", type=float, default=None, metavar="MS",
                   help="with --stalls: every rename, fsync and free-space check of the "
                        "companion waits MS (a busy SD card)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="keep the run's logs (SITL, truth log, companion) in DIR")
    p.add_argument("--fifo", type=int, default=None, metavar="PRIO",
                   help="the companion at SCHED_FIFO PRIO, the SITL and probe at PRIO + 1")
    args = p.parse_args()
    if args.fifo is not None and not 1 <= args.fifo <= 98:
        p.error("--fifo must be in 1..98")
    if not args.minutes > 0:
        p.error("--minutes must be > 0")
    if args.slow_disk is not None and (args.stalls is None or not args.slow_disk >= 0):
        p.error("--slow-disk needs --stalls, and MS >= 0")
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bimppi-stalls-") as tmp:
        stall_log = Path(tmp) / "stalls.jsonl" if args.stalls else None
        with StealSampler() as steal:
            r = e2e.companion(args.rate, args.minutes * 60.0, stall_log=stall_log,
                              threshold_ms=args.stalls or 5.0, fifo=args.fifo, out=args.out,
                              slow_disk_ms=args.slow_disk)
        if stall_log is not None:
            r["stalls"] = stall_summary(stall_log)
    r["load_average"] = {"start": load0, "end": os.getloadavg()}
    r["fifo"] = args.fifo
    r["host_steal_ms"] = sum(ms for _t, ms in steal.steals)
    r["long_gaps_steal"] = steal_during_gaps(r.get("long_gaps", []), steal.steals)
    print(f"companion at {args.rate:g} Hz for {args.minutes:g} min"
          + ("" if args.fifo is None else f", SCHED_FIFO {args.fifo} (SITL {args.fifo + 1})")
          + ("" if args.slow_disk is None else f", disk calls slowed by {args.slow_disk:g} ms")
          + " "
          f"(load average {load0[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end)")
    if "error" in r:
        print(f"ERROR {r['error']}")
    else:
        print(e2e.line("companion", r))
        print("gaps (ms)    frames   attitudes (the SITL's own)")
        for label, n in r["gap_histogram"].items():
            print(f"  {label:>7}  {n:8d}  {r['attitude_gap_histogram'][label]:8d}")
        print(f"longest gap between attitudes {r['longest_attitude_gap_ms']:.1f} ms")
        print(f"longest gap {r['longest_gap_ms']:.1f} ms, autopilot HOLDs {r['holds']}, "
              f"peak RSS growth {r.get('rss_growth_kib', '?')} KiB")
        print(f"autopilot counters changed: {r['autopilot_counter_changes']}")
        long = r["long_gaps_steal"]
        print(f"host steal time over the run (all CPUs, set-up included): "
              f"{r['host_steal_ms']:.0f} ms; frame gaps over {probe.LONG_GAP_MS:g} ms: "
              f"{len(long)}, {sum(1 for g in long if g['steal_ms'] > 0)} of them with steal")
        for g in sorted(long, key=lambda g: -g["gap_ms"])[:5]:
            print(f"  gap {g['gap_ms']:.1f} ms: host steal {g['steal_ms']:.0f} ms within it")
        for who in ("autopilot", "companion"):
            for text in r[f"{who}_texts"]:
                print(f"  {who}: {text}")
    if "stalls" in r:
        st = r["stalls"]
        print(f"stalls over {args.stalls:g} ms (whole run, set-up included): {st['count']}")
        for cause, n in st["by_cause"].items():
            print(f"  {n:6d}  {cause}")
        for s in st["longest"]:
            print(f"  longest: {s['span']} {s['wall_ms']:.1f} ms (cpu {s['cpu_ms']:.1f}, gc "
                  f"{s['gc_ms']:.1f}, {s['activities_ms']}): {s['cause']}")
    if args.json:
        args.json.write_text(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
