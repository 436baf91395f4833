"""A timestamping UDP proxy between the autopilot and whatever answers it, for the
end-to-end benchmarks: latency from each ATTITUDE forwarded to the next actuator frame
coming back, samples left unanswered, gaps between frames, the answerer's CPU time.

    answerer (companion or echo)  --up-->  probe.port  [proxy]  --up-->  autopilot (SITL)
    answerer                      <-down-- proxy                <-down-- autopilot

The proxy runs in its own process (multiprocessing, fork) so that the benchmark's other
threads never hold it up. `Recorder` is the pure accounting it feeds; one proxy serves both
the companion and the bare echo, so their figures are measured the same way.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import selectors
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MSG_ATTITUDE = 30
MSG_SET_ACTUATOR_CONTROL_TARGET = 139
MAX_DATAGRAM = 65535
GAP_BINS_MS = (2.5, 5.0, 10.0, 20.0, 50.0, 100.0)  # upper edges; the last bin is > 100 ms
# An attitude this soon after the one before was sent in one burst with it (a period at
# 400 Hz is 2.5 ms): the sender's doing, whatever the answerer then does with the pair.
BUNCHED_MS = 0.5
# Frame gaps longer than this are kept with their times (perf_counter: CLOCK_MONOTONIC on
# Linux, one clock for every process), at most MAX_LONG_GAPS of them.
LONG_GAP_MS = 10.0
MAX_LONG_GAPS = 1000


def message_ids(datagram: bytes) -> list[int]:
    """The MAVLink message ids in one datagram (v1 and v2 framing; junk ends the scan)."""
    ids: list[int] = []
    i, n = 0, len(datagram)
    while i + 8 <= n:
        magic = datagram[i]
        if magic == 0xFD:
            plen, incompat = datagram[i + 1], datagram[i + 2]
            if i + 10 > n:
                break
            ids.append(datagram[i + 7] | datagram[i + 8] << 8 | datagram[i + 9] << 16)
            i += 12 + plen + (13 if incompat & 1 else 0)
        elif magic == 0xFE:
            ids.append(datagram[i + 5])
            i += 8 + datagram[i + 1]
        else:
            break
    return ids


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) by nearest rank on the sorted values; nan when empty."""
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def gap_histogram(gaps_ms: list[float]) -> dict[str, int]:
    """Counts of frame gaps per bin: '<=2.5', ..., '<=100', '>100' (ms)."""
    labels = [f"<={b:g}" for b in GAP_BINS_MS] + [f">{GAP_BINS_MS[-1]:g}"]
    counts = dict.fromkeys(labels, 0)
    for g in gaps_ms:
        for edge, label in zip(GAP_BINS_MS, labels, strict=False):
            if g <= edge:
                counts[label] += 1
                break
        else:
            counts[labels[-1]] += 1
    return counts


@dataclass
class Recorder:
    """Pure: fed the times (s) at which attitudes went down and frames came up."""

    latencies_ms: list[float] = field(default_factory=list)
    gaps_ms: list[float] = field(default_factory=list)
    # between attitudes: a gap here is the autopilot's (the SITL's) own, not the answerer's
    attitude_gaps_ms: list[float] = field(default_factory=list)
    attitudes: int = 0
    unanswered: int = 0  # an attitude followed by another before any frame
    extra_frames: int = 0  # frames with no attitude pending (a second answer, or unsolicited)
    # (end, ms) of every frame gap over LONG_GAP_MS: when they were, to set beside the host
    long_gaps: list[tuple[float, float]] = field(default_factory=list)
    _pending: float | None = None
    _last_frame: float | None = None
    _last_attitude: float | None = None

    def on_attitude(self, t: float) -> None:
        self.attitudes += 1
        if self._last_attitude is not None:
            self.attitude_gaps_ms.append(1e3 * (t - self._last_attitude))
        self._last_attitude = t
        if self._pending is not None:
            self.unanswered += 1
        self._pending = t

    def on_frame(self, t: float) -> None:
        if self._last_frame is not None:
            gap_ms = 1e3 * (t - self._last_frame)
            self.gaps_ms.append(gap_ms)
            if gap_ms > LONG_GAP_MS and len(self.long_gaps) < MAX_LONG_GAPS:
                self.long_gaps.append((t, gap_ms))
        self._last_frame = t
        if self._pending is None:
            self.extra_frames += 1
            return
        self.latencies_ms.append(1e3 * (t - self._pending))
        self._pending = None

    def summary(self) -> dict[str, Any]:
        lat, gaps = self.latencies_ms, self.gaps_ms
        # Skipped: attitudes that got no frame at all. Two attitudes that arrive together
        # and get two frames are both answered, though the first one's frame comes after
        # the second attitude (counted in `unanswered` and `extra_frames`).
        skipped = max(self.attitudes - len(lat) - self.extra_frames, 0)
        return {
            "attitudes": self.attitudes, "answered": len(lat), "unanswered": self.unanswered,
            "skipped": skipped,
            "skipped_pct": 100.0 * skipped / self.attitudes if self.attitudes else
            float("nan"),
            "extra_frames": self.extra_frames,
            "p50_ms": percentile(lat, 0.5), "p99_ms": percentile(lat, 0.99),
            "max_ms": max(lat) if lat else float("nan"),
            "longest_gap_ms": max(gaps) if gaps else float("nan"),
            "gap_histogram": gap_histogram(gaps),
            "longest_attitude_gap_ms": max(self.attitude_gaps_ms) if self.attitude_gaps_ms
            else float("nan"),
            "attitude_gap_histogram": gap_histogram(self.attitude_gaps_ms),
            "attitudes_bunched": sum(1 for g in self.attitude_gaps_ms if g < BUNCHED_MS),
            "long_gaps": [list(g) for g in self.long_gaps],
        }


def _per_thread(pid: int, name: str, read: Callable[[str], Any]) -> Iterator[Any]:
    """`read` of /proc/PID/task/*/`name`, for every thread of `pid` still there."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            yield read((task / name).read_text())
        except (OSError, ValueError, IndexError):
            continue  # a thread that just ended


def cpu_seconds(pid: int) -> float:
    """CPU time (s) of every thread of `pid` so far, from schedstat (ns resolution)."""
    return sum(_per_thread(pid, "schedstat", lambda text: int(text.split()[0]))) / 1e9


def user_kernel_ticks(stat: str) -> tuple[int, int]:
    """(utime, stime) clock ticks from one /proc/.../stat line. The command name in
    parentheses may hold spaces and parentheses: the fields are counted after its last ')'."""
    fields = stat[stat.rindex(")") + 2:].split()
    return int(fields[11]), int(fields[12])  # the 14th and 15th fields of the line


def cpu_ticks(pid: int) -> tuple[int, int]:
    """(user, kernel) clock ticks of every thread of `pid` so far. Ticks are sampled: their
    ratio splits cpu_seconds' precise total, they are not a total themselves."""
    user = kernel = 0
    for u, k in _per_thread(pid, "stat", user_kernel_ticks):
        user, kernel = user + u, kernel + k
    return user, kernel


def kernel_share(user_ticks: int, kernel_ticks: int) -> float:
    """The part of the CPU time spent in the kernel (system calls, the network stack, the
    wake-ups): nan when no tick fell in the window."""
    total = user_ticks + kernel_ticks
    return kernel_ticks / total if total > 0 else float("nan")


def _proxy(listen: socket.socket, upstream_port: int, measuring: Any, stop: Any,
           results: Any) -> None:
    up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    up.bind(("127.0.0.1", 0))
    target = ("127.0.0.1", upstream_port)
    sel = selectors.DefaultSelector()
    sel.register(listen, selectors.EVENT_READ, "up")
    sel.register(up, selectors.EVENT_READ, "down")
    answerer: tuple[str, int] | None = None
    rec = Recorder()
    was_measuring = False
    clock = time.perf_counter
    while not stop.is_set():
        now_measuring = measuring.is_set()
        if now_measuring and not was_measuring:
            rec = Recorder()
        was_measuring = now_measuring
        for key, _ in sel.select(0.05):
            sock = key.fileobj
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)  # type: ignore[union-attr]
            except BlockingIOError:
                continue
            t = clock()
            if key.data == "up":
                answerer = addr
                up.sendto(data, target)
                if now_measuring and MSG_SET_ACTUATOR_CONTROL_TARGET in message_ids(data):
                    rec.on_frame(t)
            elif answerer is not None:
                listen.sendto(data, answerer)
                if now_measuring and MSG_ATTITUDE in message_ids(data):
                    rec.on_attitude(t)
    results.put(rec.summary())
    up.close()


class Probe:
    """The proxy process: `port` for the answerer, forwarding to `upstream_port`;
    measure(seconds, pid) returns the recorder's summary plus the pid's CPU share."""

    def __init__(self, upstream_port: int) -> None:
        ctx = mp.get_context("fork")
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._listen.bind(("127.0.0.1", 0))
        self.port = self._listen.getsockname()[1]
        self._measuring, self._stop = ctx.Event(), ctx.Event()
        self._results: Any = ctx.Queue()
        self._proc = ctx.Process(target=_proxy, args=(self._listen, upstream_port,
                                                      self._measuring, self._stop,
                                                      self._results), daemon=True)
        self._proc.start()

    @property
    def pid(self) -> int:
        """The proxy process's pid."""
        assert self._proc.pid is not None
        return self._proc.pid

    def measure(self, seconds: float, pid: int | None) -> dict[str, Any]:
        c0 = cpu_seconds(pid) if pid else 0.0
        ticks0 = cpu_ticks(pid) if pid else (0, 0)
        rss0 = rss_kib(pid) if pid else None
        peak = rss0 or 0
        t0 = time.perf_counter()
        end = t0 + seconds
        self._measuring.set()
        while (left := end - time.perf_counter()) > 0:
            time.sleep(min(left, 1.0))
            if pid:
                peak = max(peak, rss_kib(pid) or 0)
        c1 = cpu_seconds(pid) if pid else 0.0
        ticks1 = cpu_ticks(pid) if pid else (0, 0)
        wall = time.perf_counter() - t0
        self._stop.set()
        out = self._results.get(timeout=10)
        if pid:
            out["cpu_pct"] = 100.0 * (c1 - c0) / wall
            out["cpu_us_per_answer"] = 1e6 * (c1 - c0) / max(out["answered"], 1)
            share = kernel_share(ticks1[0] - ticks0[0], ticks1[1] - ticks0[1])
            out["cpu_kernel_share"] = share
            out["cpu_kernel_us_per_answer"] = share * out["cpu_us_per_answer"]
        out["seconds"] = wall
        if rss0 is not None:
            out["rss_start_kib"], out["rss_peak_kib"] = rss0, peak
            out["rss_growth_kib"] = peak - rss0
        return out

    def close(self) -> None:
        self._stop.set()
        self._proc.join(5)
        if self._proc.is_alive():
            self._proc.kill()
        self._listen.close()


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return True
