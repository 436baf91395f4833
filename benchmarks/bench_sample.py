"""One ATTITUDE sample through the whole companion, in one process: the node's own loop
round (Node.poll_once: select, receive, decode, the inspection loop, the frame's encode and
send, the sample log, the periodic work) on real loopback sockets, timed by this thread's
CPU clock. A figure to compare two versions of the per-sample path on a loaded machine,
where e2e.py's run-to-run spread hides a few microseconds. Figures only, never asserts.

    python benchmarks/bench_sample.py [--samples N] [--repeat R] [--delay-ms D] [--profile]
                                      [--vehicle-config NAME] [--parts [--cold]]

The peer is a raw socket in this process, not timed: a HEARTBEAT with the autopilot armed
in INSPECT (the node adopts it and streams, as after a companion restart), then ATTITUDE
samples 2.5 ms apart in autopilot time (not paced: the node answers each before the next
is sent), and every 10th frame echoed as applied `--delay-ms` later (the delay estimator
and the predictor run as in flight). The GCS link is open and silent. Besides the round's
CPU it gives the part of it before the frame's send: the companion's share of the latency.
`--vehicle-config adaptive` runs the adaptive controller with its load estimator.

`--parts` puts the per-sample path beside the bare echo (benchmarks/echo.py's loop body:
pymavlink's recv_match and set_actuator_control_target_send on the same kind of socket,
same peer), in rounds interleaved in one process: the whole companion; the companion with
its tracking core (predictor, controller, mixer, PWM map) replaced by the output it gave
first ("without the control law"); and with the whole inspection loop replaced by the step
it gave first ("the node alone": receive, decode, dispatch, encode, send, log, periodic
work). The stand-ins are measurement only: they show where the companion's time goes
against the echo's. `--cold` disturbs the caches before every sample, untimed (a 4 MB
copy and some unrelated interpreter work), as a process woken after others ran would
find them.
"""

from __future__ import annotations

import argparse
import collections
import cProfile
import json
import math
import os
import pstats
import socket
import statistics
import tempfile
import time
from typing import Any

from bimppi_link.processes import free_udp_port

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink's first import (echo's too)

from echo import CONTROLS as ECHO_CONTROLS
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link import config
from bimppi_link.link import settings as companion_settings
from bimppi_link.link.hot_codec import FrameEncoder
from bimppi_link.link.node import Node
from bimppi_link.modes import State
from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    AUTOPILOT_COMPID,
    AUTOPILOT_CONTRACT_VERSION,
    COMPANION_COMPID,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    CopterMode,
    EchoState,
)

PERIOD_MS = 2.5  # 400 Hz in autopilot time
ECHO_EVERY = 10
SETTLE_SAMPLES = 800  # the ramp-in done, the delay estimate settled


class _Discard:
    def write(self, _buf: bytes) -> None:
        pass


def attitude_datagram(mav: Any, boot_ms: float) -> tuple[bytes, float]:
    """The peer's ATTITUDE at autopilot time `boot_ms`, and its roll (rad): a slow swing."""
    roll = 0.02 * math.sin(boot_ms / 700.0)
    return bytes(mav.attitude_encode(int(boot_ms), roll, 0.0, 0.0, 0.0, 0.0, 0.0
                                     ).pack(mav)), roll


class Bench:
    """A node on loopback and the peer that feeds it."""

    def __init__(self, log_dir: str, delay_ms: float,
                 overrides: dict[str, object] | None = None,
                 vehicle_config: str = "tuned") -> None:
        ap_port, gcs_port = free_udp_port(), free_udp_port()
        settings = companion_settings.load(None, {
            "link.autopilot_url": f"udpin:127.0.0.1:{ap_port}",
            "link.gcs_url": f"udpin:127.0.0.1:{gcs_port}", "logs.dir": log_dir,
            "streams.attitude_hz": 1000.0 / PERIOD_MS, "vehicle_config": vehicle_config,
            **(overrides or {})})
        self.node = Node(settings, config.load(vehicle_config))
        self.sent_at: float | None = None  # this thread's CPU clock at the round's first send
        self.to_send = 0.0
        self._timed_writes(self.node.ap)
        self.peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer.bind(("127.0.0.1", 0))
        self.peer.setblocking(False)
        self.to_node = ("127.0.0.1", ap_port)
        self.mav = mavlink2.MAVLink(_Discard(), 1, 1)
        self.parser = mavlink2.MAVLink(_Discard(), 1, 1)
        self.parser.robust_parsing = True
        self.boot_ms = 10_000.0
        self.delay_ms = delay_ms
        self.frames = 0
        self.in_flight: collections.deque[tuple[float, Any]] = collections.deque()

    def _timed_writes(self, link: Any) -> None:
        """Note when the round first writes to the autopilot: the frame, in a round that
        answers a sample (the node's heartbeat and requests come after it, in the round's
        periodic work)."""
        write = link.write

        def timed(buf: bytes) -> Any:
            if self.sent_at is None:
                self.sent_at = time.thread_time()
            return write(buf)

        link.write = timed

    def _send(self, msg: Any) -> None:
        self.peer.sendto(bytes(msg.pack(self.mav)), self.to_node)
        self.node.poll_once(0.1)

    def heartbeat(self) -> None:
        """The autopilot's HEARTBEAT, and the echo that goes with it in every mode (it
        carries the contract version)."""
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_SAFETY_ARMED
        self._send(self.mav.heartbeat_encode(2, 3, base, int(CopterMode.INSPECT), 4))
        if self.frames == 0:
            self._send(self.mav.actuator_control_target_encode(
                0, int(EchoState.NOT_INSPECTING), [0.0] * 7 + [AUTOPILOT_CONTRACT_VERSION]))

    def settle(self) -> None:
        """Into I and streaming, the ramp-in done and the delay estimate settled."""
        self.heartbeat()
        for i in range(SETTLE_SAMPLES):
            if i % 400 == 0:
                self.heartbeat()
            self.sample()

    def send_attitude(self) -> float:
        """The next ATTITUDE sample to the node, not yet handled: its roll, rad."""
        self.boot_ms += PERIOD_MS
        data, roll = attitude_datagram(self.mav, self.boot_ms)
        self.peer.sendto(data, self.to_node)
        return roll

    def sample(self) -> float:
        """One ATTITUDE answered: this thread's CPU seconds in the node's loop round
        (`to_send`: of them, those before the frame's send)."""
        self.send_attitude()
        t = self.boot_ms
        self.sent_at = None
        c0 = time.thread_time()
        self.node.poll_once(0.1)
        c1 = time.thread_time()
        self.to_send = (self.sent_at if self.sent_at is not None else c1) - c0
        self._collect_frames(t)
        return c1 - c0

    def _collect_frames(self, t: float) -> None:
        while True:
            try:
                data = self.peer.recv(65535)
            except BlockingIOError:
                break
            if data[7] | (data[8] << 8) | (data[9] << 16) != FrameEncoder.MSG_ID:
                continue
            self.frames += 1
            if self.frames % ECHO_EVERY == 0:
                for m in self.parser.parse_buffer(data) or []:
                    self.in_flight.append((t + self.delay_ms, m))
        while self.in_flight and self.in_flight[0][0] <= t:
            applied_at, frame = self.in_flight.popleft()
            age_ms = t - applied_at
            controls = [*frame.controls[:4], age_ms, 0.0, 0.0, AUTOPILOT_CONTRACT_VERSION]
            self._send(self.mav.actuator_control_target_encode(
                frame.time_usec, int(EchoState.ACTIVE), controls))

    def close(self) -> None:
        self.node.close()
        self.peer.close()


class EchoBench:
    """benchmarks/echo.py's loop body in this process: receive an ATTITUDE through
    pymavlink, answer it with a fixed frame. The same peer pattern as Bench's samples."""

    def __init__(self) -> None:
        port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                               source_component=COMPANION_COMPID)
        self.peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer.bind(("127.0.0.1", 0))
        self.peer.setblocking(False)
        self.to_echo = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(_Discard(), 1, 1)
        self.boot_ms = 10_000.0
        self.frames = 0
        # pymavlink's udpin link learns where to answer from what it hears first.
        self.peer.sendto(bytes(self.mav.heartbeat_encode(2, 3, 0, 0, 4).pack(self.mav)),
                         self.to_echo)
        self.conn.recv_match(blocking=True, timeout=1.0)

    def sample(self) -> float:
        self.boot_ms += PERIOD_MS
        self.peer.sendto(attitude_datagram(self.mav, self.boot_ms)[0], self.to_echo)
        c0 = time.thread_time()
        if self.conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2) is not None:
            self.conn.mav.set_actuator_control_target_send(
                time.monotonic_ns() // 1000, ACTUATOR_GROUP, 1, AUTOPILOT_COMPID,
                ECHO_CONTROLS)
        cpu = time.thread_time() - c0
        while True:
            try:
                self.peer.recv(65535)
            except BlockingIOError:
                break
            self.frames += 1
        return cpu

    def close(self) -> None:
        self.conn.close()
        self.peer.close()


def _first_answer_kept(obj: Any, name: str) -> None:
    """Replace the method `name` of `obj` by the answer its first call gives (a stand-in
    for measuring the rest of the path without it)."""
    real = getattr(obj, name)
    kept: list[Any] = []

    def replay(*args: Any, **kwargs: Any) -> Any:
        if not kept:
            kept.append(real(*args, **kwargs))
        return kept[0]

    setattr(obj, name, replay)


class _CacheDisturber:
    """Untimed work between samples that leaves the caches cold: a 4 MB copy (twice the
    host's L2, as another process's work between two samples) and a JSON dump of a
    1000-entry dict (other interpreter code)."""

    def __init__(self) -> None:
        self.src = bytes(range(256)) * (4 << 12)
        self.dst = bytearray(len(self.src))
        self.junk = {str(i): [i * 0.5] * 8 for i in range(1000)}

    def __call__(self) -> None:
        self.dst[:] = self.src
        json.dumps(self.junk)


def _first_step_kept(loop: Any) -> None:
    """The inspection loop's `attitude` replaced by the step its first call gives, the
    frame in it sent through the node's `send` as the real loop sends it."""
    real = loop.attitude
    kept: list[Any] = []

    def replay(sample: Any, send: Any = None) -> Any:
        if not kept:
            kept.append(real(sample))
        step = kept[0]
        if send is not None and step.frame is not None:
            send(step.frame)
        return step

    loop.attitude = replay


PARTS = ("companion", "without the control law", "the node alone", "echo")


def measure_parts(samples: int, repeat: int, delay_ms: float, cold: bool = False
                  ) -> dict[str, Any]:
    """CPU per sample (p50 of each round, us) of each of PARTS, rounds interleaved. A
    node waits while the others run: its stale limit is set to the longest allowed, and
    the rounds kept short, so that the waits are not reported as a stale attitude (a
    path that is not the one measured)."""
    with tempfile.TemporaryDirectory(prefix="bimppi-bench-parts-") as tmp:
        benches: dict[str, Any] = {}
        try:
            for part in PARTS[:3]:
                bench = benches[part] = Bench(os.path.join(tmp, str(len(benches))), delay_ms,
                                              {"streams.stale_ms": 1000.0})
                bench.settle()
                if bench.node.machine.state is not State.I:
                    return {"error": f"the node is in {bench.node.machine.state.value}"}
            _first_answer_kept(benches[PARTS[1]].node.loop.core, "step")
            _first_step_kept(benches[PARTS[2]].node.loop)
            benches[PARTS[3]] = EchoBench()
            p50: dict[str, list[float]] = {part: [] for part in PARTS}
            frames0 = {part: b.frames for part, b in benches.items()}
            disturb = _CacheDisturber() if cold else None
            for _ in range(repeat):
                for part, bench in benches.items():
                    cpu = []
                    for i in range(samples):
                        if i % 400 == 0 and part != PARTS[3]:
                            bench.heartbeat()
                        if disturb is not None:
                            disturb()
                        cpu.append(bench.sample())
                    p50[part].append(1e6 * statistics.median(cpu))
            for part in PARTS:
                answered = benches[part].frames - frames0[part]
                if answered != samples * repeat:
                    return {"error": f"{part}: {answered} frames for {samples * repeat} "
                                     "samples: not the answering path"}
            return {"samples": samples * repeat, "p50_us": p50, "cold": cold}
        finally:
            for bench in benches.values():
                bench.close()


def measure(samples: int, repeat: int, delay_ms: float, profile: bool = False,
            vehicle_config: str = "tuned") -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="bimppi-bench-sample-") as tmp:
        bench = Bench(tmp, delay_ms, vehicle_config=vehicle_config)
        try:
            bench.settle()
            node = bench.node
            if node.machine.state is not State.I:
                return {"error": f"the node is in {node.machine.state.value}, not I"}
            rounds: list[list[float]] = []
            profiler = cProfile.Profile() if profile else None
            frames0 = bench.frames
            to_send: list[list[float]] = []
            for _ in range(repeat):
                cpu, before_send = [], []
                if profiler is not None:
                    profiler.enable()
                for i in range(samples):
                    if i % 400 == 0:
                        bench.heartbeat()  # as the autopilot's 1 Hz, a little more often
                    cpu.append(bench.sample())
                    before_send.append(bench.to_send)
                if profiler is not None:
                    profiler.disable()
                rounds.append(cpu)
                to_send.append(before_send)
            row: dict[str, Any] = {
                "samples": samples * repeat, "frames": bench.frames - frames0,
                "delay_estimate_ms": 1e3 * (node.loop.delay_estimator.estimate or 0.0),
                "mean_us": [1e6 * statistics.fmean(r) for r in rounds],
                "p50_us": [1e6 * statistics.median(r) for r in rounds],
                "to_send_p50_us": [1e6 * statistics.median(r) for r in to_send]}
            if profiler is not None:
                row["profile"] = profiler
            return row
        finally:
            bench.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=4000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--delay-ms", type=float, default=10.0, help="the echo's loop delay")
    p.add_argument("--profile", action="store_true", help="cProfile the timed rounds "
                   "(the profiler's overhead inflates the figures)")
    p.add_argument("--parts", action="store_true", help="the companion, without its control "
                   "law, and without its inspection loop, beside the bare echo")
    p.add_argument("--cold", action="store_true", help="with --parts: caches disturbed "
                   "before every sample (shorter rounds, within the stale limit)")
    p.add_argument("--vehicle-config", default="tuned", choices=sorted(config.SHIPPED),
                   help="the companion's shipped vehicle configuration (not with --parts)")
    args = p.parse_args()
    if args.parts:  # short rounds, many of them (measure_parts)
        _print_parts(measure_parts(min(args.samples, 30 if args.cold else 250),
                                   max(args.repeat, 48 if args.cold else 24), args.delay_ms,
                                   args.cold))
        return
    r = measure(args.samples, args.repeat, args.delay_ms, args.profile, args.vehicle_config)
    if "error" in r:
        raise SystemExit(r["error"])
    print(f"{r['samples']} ATTITUDE samples, {r['frames']} frames, loop delay estimate "
          f"{r['delay_estimate_ms']:.1f} ms")
    print("CPU per sample, each round: mean " + " ".join(f"{v:.1f}" for v in r["mean_us"])
          + " us; p50 " + " ".join(f"{v:.1f}" for v in r["p50_us"]) + " us")
    print("  of it before the frame's send, p50 each round: "
          + " ".join(f"{v:.1f}" for v in r["to_send_p50_us"]) + " us")
    if args.profile:
        pstats.Stats(r["profile"]).sort_stats("tottime").print_stats(30)


def _print_parts(r: dict[str, Any]) -> None:
    if "error" in r:
        raise SystemExit(r["error"])
    p50 = r["p50_us"]
    echo = statistics.median(p50["echo"])
    print(f"CPU per sample, p50 of each of {len(p50['echo'])} interleaved rounds "
          f"({r['samples']} samples each part" + (", caches disturbed before each"
                                                  if r["cold"] else "") + "):")
    for part in PARTS:
        mid = statistics.median(p50[part])
        print(f"  {part:24s} {mid:6.1f} us [{min(p50[part]):.1f}, {max(p50[part]):.1f}]"
              f"  {mid / echo:4.2f}x the echo")


if __name__ == "__main__":
    main()
