"""Fuzz the MAVLink inputs of the companion (both links) and of the SITL vehicle.

    python benchmarks/fuzz.py [--inputs N] [--seed S] [--surface NAME ...]

Each surface gets N datagrams (default 100,000) drawn from: random bytes; MAVLink 1 and 2
frames truncated or with flipped bits; valid frames of every message of the dialect with
hostile fields (NaN, infinities, extremes, random bytes), some signed with the right key,
some with a wrong one; and command floods addressed to the endpoint. The endpoint runs its
real receive and handling code; only its sockets are replaced by in-memory ones, so nothing
depends on the host's timing and every output can be checked. Printed per surface:

    inputs, crashes (an exception out of, or caught inside, the handling code), hangs (one
    input taking over HANG_S), out-of-range outputs, unaccounted inputs (datagrams the
    endpoint did not count as decoded or dropped by reason)

and all of the last four must be 0 (exit status 1 otherwise). tests/unit/test_fuzz.py
drives the same surfaces with hypothesis, briefly, in CI.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import math
import random
import re
import struct
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bimppi_link import config
from bimppi_link.link import settings as companion_settings
from bimppi_link.link.mav import mavlink
from bimppi_link.link.node import Node
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    AUTOPILOT_COMPID,
    AUTOPILOT_CONTRACT_VERSION,
    COMPANION_COMPID,
    GCS_COMPID,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_START,
)
from bimppi_link.texts import TOTAL_BURST, TOTAL_PER_S

HANG_S = 1.0
KEY = bytes(range(32))
SYSID = 1
PEER = ("127.0.0.1", 40000)
SPECIAL_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38,
                  1e-45, 1.0, -1.0, 2.0, 1e9)
COMMANDS = (MAV_CMD_DO_SET_MODE, MAV_CMD_PLAN_START, MAV_CMD_PLAN_ABORT, 511, 512, 400, 0,
            65535)
MAP: dict[int, Any] = mavlink.mavlink_map
MSG_IDS = sorted(MAP)


# --- inputs (pure, from a seeded random.Random) ----------------------------------------------
def _values(fmt: str, rng: random.Random) -> list[Any]:
    out: list[Any] = []
    for count, code in re.findall(r"(\d*)([a-zA-Z?])", fmt.lstrip("<")):
        n = int(count) if count else 1
        if code == "s":
            out.append(bytes(rng.randrange(256) for _ in range(n)))
            continue
        for _ in range(n):
            if code in "fd":
                out.append(rng.choice(SPECIAL_FLOATS) if rng.random() < 0.5
                           else rng.uniform(-1e6, 1e6))
            else:
                bits = struct.calcsize(code) * 8
                signed = code.islower()
                low, high = (-(1 << bits - 1), (1 << bits - 1) - 1) if signed \
                    else (0, (1 << bits) - 1)
                out.append(rng.choice((low, high, 0, 1, rng.randint(low, high))))
    return out


def _payload(msg_id: int, rng: random.Random, values: list[Any] | None = None) -> bytes:
    cls = MAP[msg_id]
    fmt = cls.unpacker.format
    return struct.pack(fmt, *(values if values is not None else _values(fmt, rng)))


def frame(msg_id: int, payload: bytes, src: tuple[int, int], *, v1: bool = False,
          key: bytes | None = None, timestamp: int = 0, seq: int = 0) -> bytes:
    """A MAVLink frame with a correct CRC (and signature when `key`)."""
    crc_extra = MAP[msg_id].crc_extra if msg_id in MAP else 0
    if v1:
        body = struct.pack("<BBBBB", len(payload), seq, src[0], src[1], msg_id & 0xFF) + payload
        crc = mavlink.x25crc(body + bytes([crc_extra])).crc
        return b"\xfe" + body + struct.pack("<H", crc)
    while len(payload) > 1 and payload[-1] == 0:  # MAVLink 2 trims trailing zeros
        payload = payload[:-1]
    flags = 0x01 if key is not None else 0
    body = struct.pack("<BBBBBB", len(payload), flags, 0, seq, src[0], src[1]) \
        + struct.pack("<I", msg_id)[:3] + payload
    crc = mavlink.x25crc(body + bytes([crc_extra])).crc
    out = b"\xfd" + body + struct.pack("<H", crc)
    if key is not None:
        out += b"\x00" + struct.pack("<Q", timestamp)[:6]
        out += hashlib.sha256(key + out).digest()[:6]
    return out


class Inputs:
    """The mixture of hostile datagrams for one surface."""

    def __init__(self, rng: random.Random, src: tuple[int, int], target: tuple[int, int],
                 wall_ts: Callable[[], int]) -> None:
        self.rng, self.src, self.target, self.wall_ts = rng, src, target, wall_ts
        self.kinds: dict[str, Callable[[], bytes]] = {
            "random bytes": self.random_bytes, "truncated": self.truncated,
            "corrupted": self.corrupted, "hostile fields": self.hostile,
            "command flood": self.command, "signed": self.signed,
        }

    def random_bytes(self) -> bytes:
        rng = self.rng
        n = rng.choice((0, 1, 2, 6, 10, 12, 50, rng.randrange(300), rng.randrange(2000)))
        head = rng.choice((b"", b"\xfd", b"\xfe"))
        return head + bytes(rng.randrange(256) for _ in range(n))

    def _any_frame(self) -> bytes:
        rng = self.rng
        msg_id = rng.choice(MSG_IDS)
        src = self.src if rng.random() < 0.7 else (rng.randrange(256), rng.randrange(256))
        return frame(msg_id, _payload(msg_id, rng), src, v1=rng.random() < 0.3 and msg_id < 256,
                     seq=rng.randrange(256))

    def truncated(self) -> bytes:
        f = self._any_frame()
        return f[:self.rng.randrange(len(f))]

    def corrupted(self) -> bytes:
        f = bytearray(self._any_frame())
        for _ in range(self.rng.randint(1, 4)):
            f[self.rng.randrange(len(f))] ^= 1 << self.rng.randrange(8)
        if self.rng.random() < 0.2:  # an unknown message id with a plausible frame
            f[7:10] = struct.pack("<I", self.rng.randrange(300, 1 << 24))[:3]
        return bytes(f)

    def hostile(self) -> bytes:
        rng = self.rng
        frames = [self._any_frame() for _ in range(rng.choice((1, 1, 1, 2, 5)))]
        return b"".join(frames)

    def _command_values(self) -> list[Any]:
        rng = self.rng
        params = [rng.choice(SPECIAL_FLOATS) if rng.random() < 0.5 else rng.uniform(-400, 400)
                  for _ in range(7)]
        command = rng.choice(COMMANDS) if rng.random() < 0.8 else rng.randrange(65536)
        target = self.target if rng.random() < 0.9 else (rng.randrange(256), rng.randrange(256))
        # COMMAND_LONG wire order: param1..7, command, target_system, target_component,
        # confirmation
        return [*params, command, target[0], target[1], rng.randrange(256)]

    def command(self) -> bytes:
        rng = self.rng
        src = self.src if rng.random() < 0.9 else (rng.randrange(256), rng.randrange(256))
        return frame(76, _payload(76, rng, self._command_values()), src,
                     v1=rng.random() < 0.1, seq=rng.randrange(256))

    def signed(self) -> bytes:
        rng = self.rng
        good = rng.random() < 0.5
        key = KEY if good else bytes(rng.randrange(256) for _ in range(32))
        ts = rng.choice((self.wall_ts() + rng.randrange(1, 1000), (1 << 48) - 1, 0,
                         self.wall_ts() - 10_000_000))
        if rng.random() < 0.5:
            msg_id, payload = 76, _payload(76, rng, self._command_values())
        else:
            msg_id = rng.choice(MSG_IDS)
            payload = _payload(msg_id, rng)
        return frame(msg_id, payload, self.src, key=key, timestamp=ts, seq=rng.randrange(256))

    def next(self) -> tuple[str, bytes]:
        kind = self.rng.choice(tuple(self.kinds))
        return kind, self.kinds[kind]()


# --- in-memory sockets ------------------------------------------------------------------------
class FakePort:
    """Stands in for an endpoint's UDP transport: datagrams in, everything sent recorded."""

    datagrams = True
    connected = True
    fd = -1

    def __init__(self) -> None:
        self.inbox: deque[tuple[bytes, tuple[str, int]]] = deque()
        self.sent: list[bytes] = []

    def receive(self) -> tuple[bytes, tuple[str, int]] | None:
        return self.inbox.popleft() if self.inbox else None

    def write(self, data: bytes) -> bool:
        self.sent.append(bytes(data))
        return True

    def send_to(self, data: bytes, _addr: Any) -> bool:
        return self.write(data)

    def learn(self, _addr: Any) -> bool:
        return False

    def close(self) -> None:
        pass


# --- output checks ------------------------------------------------------------------------------
def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def out_of_range(msg: Any) -> str | None:
    """Why an output message is outside what the contract allows, or None."""
    t = msg.get_type()
    if t == "SET_ACTUATOR_CONTROL_TARGET":
        c = msg.controls
        if not _finite(*c) or any(abs(x) > 1.0 for x in c[:4]):
            return f"actuator frame {list(c)}"
    elif t == "ACTUATOR_CONTROL_TARGET" and not _finite(*msg.controls):
        return f"echo {list(msg.controls)}"
    elif t == "SERVO_OUTPUT_RAW":
        pwm = [msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw]
        if any(not 1000 <= p <= 2000 for p in pwm):
            return f"servo outputs {pwm}"
    elif t == "ATTITUDE" and not _finite(msg.roll, msg.pitch, msg.yaw, msg.rollspeed):
        return "attitude not finite"
    elif t in ("NAMED_VALUE_FLOAT",) and not _finite(msg.value):
        return f"{msg.name} = {msg.value}"
    elif t == "HEARTBEAT" and msg.get_srcComponent() == COMPANION_COMPID \
            and msg.custom_mode not in (0, 1, 2):
        return f"companion regime {msg.custom_mode}"
    return None


class OutputChecker:
    """Decodes what an endpoint sent; counts messages outside their range and text floods."""

    def __init__(self) -> None:
        self.parser = mavlink.MAVLink(None, 250, 250)
        self.parser.robust_parsing = True
        self.bad: list[str] = []
        self.texts: dict[str, deque[float]] = {}  # per link: the limit is per sender link
        self.messages = 0
        self.types: dict[str, int] = {}

    def check(self, datagrams: list[bytes], now: float, link: str = "") -> None:
        texts = self.texts.setdefault(link, deque())
        for d in datagrams:
            for m in self.parser.parse_buffer(d) or []:
                if m.get_type() == "BAD_DATA":
                    self.bad.append(f"undecodable output: {m.reason}")
                    continue
                self.messages += 1
                self.types[m.get_type()] = self.types.get(m.get_type(), 0) + 1
                why = out_of_range(m)
                if why:
                    self.bad.append(why)
                if m.get_type() == "STATUSTEXT" and m.chunk_seq == 0:
                    texts.append(now)
        # A text flood is an out-of-range output too: more than the limiter allows.
        while texts and texts[0] < now - 10.0:
            texts.popleft()
        if len(texts) > TOTAL_BURST + TOTAL_PER_S * 10.0 + 10:
            self.bad.append(f"{len(texts)} texts in 10 s on the {link or 'one'} link")
            texts.clear()


@dataclass
class Result:
    surface: str
    inputs: int = 0
    crashes: int = 0
    hangs: int = 0
    out_of_range: int = 0
    unaccounted: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)
    examples: list[str] = field(default_factory=list)
    seconds: float = 0.0
    accounting: str = ""  # the endpoint's own count of what it received
    outputs: int = 0  # messages it sent (all decoded and checked)
    output_types: dict[str, int] = field(default_factory=dict)

    def ok(self) -> bool:
        return not (self.crashes or self.hangs or self.out_of_range or self.unaccounted)

    def line(self) -> str:
        return (f"{self.surface:<22} inputs {self.inputs:>7}  crashes {self.crashes}  "
                f"hangs {self.hangs}  out-of-range outputs {self.out_of_range}  "
                f"unaccounted inputs {self.unaccounted}  ({self.seconds:.0f} s)")


# --- surfaces -------------------------------------------------------------------------------------
def _wall_ts() -> int:
    return int((time.time() - 1420070400) * 100_000)


class Companion:
    """The companion's node with signing on; its autopilot or GCS link fed in memory."""

    def __init__(self, side: str, tmp: Path, seed: int = 0) -> None:
        self.name = f"companion {side} link"
        self.side = side
        key = tmp / "key"
        key.write_bytes(KEY)
        key.chmod(0o600)
        settings = companion_settings.load(None, {
            "link.autopilot_url": f"udpin:127.0.0.1:{free_udp_port()}",
            "link.gcs_url": f"udpin:127.0.0.1:{free_udp_port()}", "link.sysid": SYSID,
            "logs.dir": str(tmp / "logs"), "logs.tlog": False,
            "link.signing_key_file": str(key), "streams.attitude_hz": 400.0})
        self.node = Node(settings, config.load())
        for conn in self.node.links:  # in memory from here on
            conn.replace_transport(FakePort())
        self.crashes: list[str] = []
        original = self.node._garbage

        def garbage(why: str) -> None:  # a handler that raised is a crash, caught
            if why.startswith(("error handling", "receive error")):
                self.crashes.append(why)
            original(why)
        self.node._garbage = garbage  # type: ignore[method-assign]
        self.conn = self.node.gcs if side == "gcs" else self.node.ap
        self.port: FakePort = self.conn.transport
        src = (255, GCS_COMPID) if side == "gcs" else (SYSID, AUTOPILOT_COMPID)
        self.gen = Inputs(random.Random(seed), src, (SYSID, COMPANION_COMPID), _wall_ts)
        # A genuine autopilot, armed in INSPECT, streams ATTITUDE at 400 Hz between the hostile
        # inputs: the node adopts it and streams frames, which are checked with the rest.
        self.boot_ms = 1000
        self.n = 0
        self.sent = 0
        hb_gcs = frame(0, _payload(0, self.gen.rng, [0, 6, 8, 0, 0, 3]), (255, GCS_COMPID))
        self._put(self.node.gcs, hb_gcs)
        self._genuine()

    def _put(self, conn: Any, data: bytes) -> None:
        conn.transport.inbox.append((data, PEER))
        if conn is self.conn:
            self.sent += 1
        self.node._drain(conn)

    def _genuine(self) -> None:
        if self.n % 400 == 0:  # INSPECT (51), armed + custom mode (129)
            self._put(self.node.ap, frame(0, _payload(0, self.gen.rng, [51, 2, 3, 129, 4, 3]),
                                          (SYSID, 1)))
        if self.n % 40 == 0:  # RC_CHANNELS at 10 Hz: collective up
            self._put(self.node.ap, frame(65, _payload(65, self.gen.rng, [
                self.boot_ms, 1500, 1500, 1650, 1500, *([1000] * 14), 8, 255]), (SYSID, 1)))
        if self.n % 40 == 20:  # its echo at 10 Hz: in HOLD, pushing (the node waits for it)
            self._put(self.node.ap, frame(140, _payload(140, self.gen.rng, [
                0, *([-0.6] * 4), 0.0, 0.0, -1.0, float(AUTOPILOT_CONTRACT_VERSION), 2]),
                (SYSID, 1)))
        self.boot_ms += 3
        roll = 0.05 * math.sin(self.boot_ms / 1000.0)
        self._put(self.node.ap, frame(30, _payload(30, self.gen.rng, [
            self.boot_ms, roll, 0.0, 0.0, 0.0, 0.0, 0.0]), (SYSID, 1)))

    def feed(self, data: bytes) -> None:
        self.port.inbox.append((data, PEER))
        self.sent += 1
        self.node._drain(self.conn)
        self.n += 1
        if self.n % 4 == 0:
            self._genuine()
        self.node._periodic(time.monotonic())

    def outputs(self) -> dict[str, list[bytes]]:
        """What was sent since the last call, per link."""
        ap, gcs = self.node.ap.transport, self.node.gcs.transport
        out = {"autopilot": ap.sent, "gcs": gcs.sent}
        ap.sent, gcs.sent = [], []
        return out

    def counted(self) -> int:
        return int(self.conn.inputs.datagrams)

    def accounting(self) -> str:
        return self.conn.inputs.describe()

    def unaccounted(self) -> int:
        # Datagrams fed that the link did not count, and counted ones without an outcome.
        return (self.sent - self.counted()) + self.conn.inputs.unaccounted

    def close(self) -> None:
        self.node.logs.close()


class Sitl:
    """The SITL vehicle's server; its companion or GCS link fed in memory, the simulation
    stepped by the harness (simulated time, so its text limits are deterministic)."""

    def __init__(self, side: str, seed: int = 0) -> None:
        from sitl import config as sim_config
        from sitl.server import Server, UdpLink
        from sitl.sim import SimVehicle

        self.name = f"sitl {side} link"
        self.vehicle = SimVehicle(sim_config.from_mapping({}), seed)
        links = [UdpLink(n, f"udpin:127.0.0.1:{free_udp_port()}", SYSID, self.vehicle.tick_us)
                 for n in ("companion", "gcs")]
        for link in links:
            link.endpoint.replace_transport(FakePort())
            link.peers = [PEER]
        self.server = Server(self.vehicle, links, log=lambda _s: None)
        self.link = links[0] if side == "companion" else links[1]
        self.crashes: list[str] = []
        self.server.log = lambda s: self.crashes.append(s) if "dropped a" in s else None
        src = (SYSID, COMPANION_COMPID) if side == "companion" else (255, GCS_COMPID)
        self.gen = Inputs(random.Random(seed), src, (SYSID, AUTOPILOT_COMPID), _wall_ts)
        self.sent = 0
        self.n = 0

    def feed(self, data: bytes) -> None:
        self.link.endpoint.transport.inbox.append((data, PEER))
        self.sent += 1
        self.server.serve(self.link)
        self.n += 1
        if self.n % 4 == 0:  # 4 inputs per 1 ms tick: 4,000 datagrams per simulated s
            self.server.step()

    def outputs(self) -> dict[str, list[bytes]]:
        out = {}
        for link in self.server.links:
            out[link.name] = link.endpoint.transport.sent
            link.endpoint.transport.sent = []
        return out

    def now(self) -> float:
        return self.vehicle.t_us / 1e6

    def counted(self) -> int:
        return int(self.link.inputs.datagrams)

    def accounting(self) -> str:
        return self.link.inputs.describe()

    def unaccounted(self) -> int:
        return (self.sent - self.counted()) + self.link.inputs.unaccounted

    def close(self) -> None:
        pass


Surface = Companion | Sitl


def make_surfaces(names: list[str], tmp: Path, seed: int) -> Iterator[Surface]:
    for name in names:
        kind, side = name.split(":")
        if kind == "companion":
            d = tmp / side
            d.mkdir(parents=True, exist_ok=True)
            yield Companion(side, d, seed)
        else:
            yield Sitl(side, seed)


SURFACES = ["companion:gcs", "companion:autopilot", "sitl:companion", "sitl:gcs"]


def run(surface: Surface, n: int, progress: Callable[[str], None] | None = None) -> Result:
    res = Result(surface.name)
    checker = OutputChecker()
    clock = surface.now if isinstance(surface, Sitl) else time.monotonic
    t_start = time.monotonic()
    for i in range(n):
        kind, data = surface.gen.next()
        res.by_kind[kind] = res.by_kind.get(kind, 0) + 1
        t0 = time.monotonic()
        try:
            surface.feed(data)
        except Exception as exc:  # escaped the endpoint's own guards
            res.crashes += 1
            if len(res.examples) < 5:
                res.examples.append(f"crash on {kind} {data[:40].hex()}: {exc!r}")
        if time.monotonic() - t0 > HANG_S:
            res.hangs += 1
            if len(res.examples) < 5:
                res.examples.append(f"hang ({time.monotonic() - t0:.1f} s) on {kind}")
        res.inputs += 1
        if i % 64 == 0 or i == n - 1:
            for link, sent in surface.outputs().items():
                checker.check(sent, clock(), link)
        if progress is not None and i and i % 20000 == 0:
            progress(f"  {surface.name}: {i} inputs")
    res.crashes += len(surface.crashes)
    res.examples.extend(surface.crashes[:3])
    res.out_of_range = len(checker.bad)
    res.examples.extend(checker.bad[:3])
    res.unaccounted = surface.unaccounted()
    res.seconds = time.monotonic() - t_start
    res.accounting = surface.accounting()
    res.outputs = checker.messages
    res.output_types = dict(sorted(checker.types.items(), key=lambda kv: -kv[1])[:6])
    return res


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--inputs", type=int, default=100_000, help="datagrams per surface")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--surface", action="append", choices=SURFACES,
                        help="only these (repeatable; default all)")
    args = parser.parse_args(argv)
    if args.inputs < 1:
        parser.error("--inputs must be >= 1")
    logging.disable(logging.WARNING)  # the endpoints log every refusal: not the point here
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for surface in make_surfaces(args.surface or SURFACES, Path(tmp), args.seed):
            res = run(surface, args.inputs, lambda s: print(s, file=sys.stderr, flush=True))
            surface.close()
            print(res.line(), flush=True)
            print("    by kind: " + ", ".join(f"{k} {v}" for k, v in res.by_kind.items()))
            print(f"    endpoint: {res.accounting}")
            print(f"    {res.outputs} messages out, all checked; most: "
                  + ", ".join(f"{k} {v}" for k, v in res.output_types.items()))
            for ex in res.examples:
                print(f"    {ex}")
            ok = ok and res.ok()
    print("all zero" if ok else "FAILURES (see above)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
