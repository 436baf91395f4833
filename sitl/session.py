"""`bimppi dev`: a SITL development session in one command, in the spirit of ArduPilot's
sim_vehicle.py. It starts the SITL vehicle, the companion (`bimppi link`) flying it and,
with `--mavproxy`, MAVProxy with the bimppi module loaded; it routes MAVLink between them
and any number of ground stations; it stops everything on Ctrl-C or SIGTERM.

The router (this process) joins the SITL's GCS port and the companion's GCS port into one
ground-station port: every datagram from either goes to every ground station (the peers
of the port, up to sitl.server.MAX_PEERS, and every `--out` target), except that one
addressed to a system (an answer: COMMAND_ACK, PARAM_VALUE to ...) goes only to the ground
stations heard with that sysid, as mavlink-router routes; every datagram from a ground
station goes to both (each ignores what is not addressed to it). So one
`bimppi gcs status` with its default URL sees the autopilot and the companion, and
several programs can use the session at once.

The vehicle and the companion run in their own process group (Ctrl-C reaches only this
process and MAVProxy, which keeps the terminal); this process then stops them in order:
MAVProxy, companion, vehicle, SIGKILL after a grace period. On Linux the kernel sends each
child SIGTERM if this process dies without stopping them.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import select
import signal
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link.link.endpoint import Endpoint
from bimppi_link.link.endpoint import LinkError as EndpointError
from bimppi_link.processes import free_udp_port

from .server import MAX_PEERS, LinkError, parse_out

DEFAULT_GCS_PORT = 14550
MODULE = "bimppi_link.gcs.mavproxy_bimppi"
STOP_GRACE_S = 5.0
PACKAGE_ROOT = Path(__file__).resolve().parents[1]  # holds sitl/ and bimppi_link/
Address = tuple[str, int]


# --- what to start (pure) -------------------------------------------------------------------
@dataclass(frozen=True)
class Ports:
    """The session's ports on loopback: the one for ground stations, and the inner ones."""

    gcs: int  # the router's ground-station port (what users connect to)
    sitl_companion: int  # the SITL's companion link (the companion's --autopilot)
    sitl_gcs: int  # the SITL's own GCS port (the router's side)
    companion_gcs: int  # the companion's GCS port (the router's side)


@dataclass(frozen=True)
class Child:
    name: str
    argv: list[str]
    foreground: bool = False  # MAVProxy: keeps the terminal (its console)


def children(args: argparse.Namespace, ports: Ports, log_dir: Path) -> list[Child]:
    """The processes of the session, in start order."""
    py = sys.executable
    sitl = [py, "-m", "sitl", "--companion", f"udpin:127.0.0.1:{ports.sitl_companion}",
            "--gcs", f"udpin:127.0.0.1:{ports.sitl_gcs}", "--seed", str(args.seed),
            "--speedup", f"{args.speedup:g}"]
    if args.scenario:
        sitl += ["--scenario", args.scenario]
    if args.sitl_config:
        sitl += ["--config", args.sitl_config]
    link = [py, "-m", "bimppi_link", "link", "--autopilot",
            f"udpout:127.0.0.1:{ports.sitl_companion}", "--gcs",
            f"udpin:127.0.0.1:{ports.companion_gcs}", "--log-dir", str(log_dir / "companion")]
    if args.vehicle_config:
        link += ["--vehicle-config", args.vehicle_config]
    if args.config:
        link += ["--config", args.config]
    out = [Child("vehicle", sitl), Child("companion", link)]
    if args.mavproxy:
        out.append(Child("mavproxy", [py, "-m", "MAVProxy.mavproxy",
                                      f"--master=udpout:127.0.0.1:{ports.gcs}",
                                      "--cmd", f"module load {MODULE}",
                                      *args.mavproxy_arg], foreground=True))
    return out


def banner(ports: Ports, outs: Sequence[Address], started: Sequence[tuple[str, int]],
           log_dir: Path) -> list[str]:
    """What the session tells the user: what runs, where to connect."""
    url = f"udpout:127.0.0.1:{ports.gcs}"
    lines = [f"bimppi dev: {', '.join(f'{n} (pid {p})' for n, p in started)}; "
             f"logs in {log_dir}",
             f"  ground stations: udp 127.0.0.1:{ports.gcs}, up to {MAX_PEERS} at once, each "
             "sees the autopilot and the companion:",
             f"    bimppi gcs status --url {url}",
             f"    mavproxy.py --master={url} --cmd 'module load {MODULE}'",
             f"    QGroundControl: a UDP link to 127.0.0.1:{ports.gcs}"]
    if outs:
        lines.append("  also sent to (--out): " + ", ".join(f"{h}:{p}" for h, p in outs))
    lines += [f"  inside: vehicle GCS port udp 127.0.0.1:{ports.sitl_gcs}, companion GCS port "
              f"udp 127.0.0.1:{ports.companion_gcs}, vehicle <-> companion udp "
              f"127.0.0.1:{ports.sitl_companion}",
              "  Ctrl-C stops everything"]
    return lines


# --- the router -----------------------------------------------------------------------------
MAVLINK2_STX, MAVLINK1_STX = 0xFD, 0xFE


def source_system(data: bytes) -> int | None:
    """The sender's sysid from the header of a MAVLink 2 or 1 frame; None if it is none."""
    if len(data) >= 6 and data[0] == MAVLINK2_STX:
        return data[5]
    if len(data) >= 4 and data[0] == MAVLINK1_STX:
        return data[3]
    return None


class TargetReader:
    """The target_system of a datagram holding one message (None: none, 0 or unreadable:
    then it goes to everyone)."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None)
        self.mav.robust_parsing = True

    def target_system(self, data: bytes) -> int | None:
        mav = self.mav
        mav.buf = bytearray()  # every datagram on its own, as sitl.server reads them
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        try:
            msgs = [m for m in mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        except Exception:  # garbage is forwarded to everyone, never fatal
            return None
        if len(msgs) != 1:
            return None
        return getattr(msgs[0], "target_system", None) or None


@dataclass
class RouterStats:
    up: int = 0  # datagrams from the vehicle or the companion to the ground stations
    down: int = 0  # ... from ground stations to both
    send_errors: int = 0
    peers: list[Address] = field(default_factory=list)


# The router encodes nothing, but every endpoint speaks as some (sysid, compid).
ROUTER_SYSID, ROUTER_COMPID = 0, 0


class Router:
    """Raw datagram forwarding between the ground-station port and the two inner ports, on
    the one MAVLink endpoint class (bimppi_link/link/endpoint.py): it opens, binds and sends;
    the router forwards bytes as they came, without parsing them."""

    def __init__(self, gcs_port: int, upstreams: Sequence[int], outs: Sequence[Address],
                 host: str = "127.0.0.1") -> None:
        try:  # peers are the router's: it learns them from every datagram, parsed or not
            self.server = Endpoint(f"udpin:{host}:{gcs_port}", sysid=ROUTER_SYSID,
                                   compid=ROUTER_COMPID, name="ground-station port",
                                   learn_peers=False)
        except EndpointError as exc:
            why = os.strerror(exc.errno) if exc.errno else str(exc)
            raise OSError(exc.errno, f"cannot open the ground-station port udp "
                                     f"{host}:{gcs_port}: {why}") from None
        self.outs = list(outs)
        self.peers: list[Address] = []  # learned, least recently heard first
        self.systems: dict[int, list[Address]] = {}  # sysid -> where it was heard from
        self.targets = TargetReader()
        self.up: list[Endpoint] = []
        try:
            for port in upstreams:
                self.up.append(Endpoint(f"udpout:127.0.0.1:{port}", sysid=ROUTER_SYSID,
                                        compid=ROUTER_COMPID, name="inner port"))
        except EndpointError:
            self.close()
            raise
        self.stats = RouterStats()

    def _learn(self, addr: Address, data: bytes) -> None:
        sysid = source_system(data)
        if sysid is not None:
            heard = self.systems.setdefault(sysid, [])
            if addr not in heard:
                heard.append(addr)
                del heard[:-MAX_PEERS]
        if addr in self.outs:
            return
        if addr in self.peers:
            self.peers.remove(addr)
        self.peers.append(addr)
        del self.peers[:-MAX_PEERS]

    def pump(self, timeout: float) -> None:
        links = [self.server, *self.up]
        try:
            ready, _, _ = select.select([link.fd for link in links], [], [], timeout)
        except InterruptedError:
            return
        for link in links:
            if link.fd not in ready:
                continue
            for _ in range(256):
                try:
                    got = link.recv_raw()
                except EndpointError:
                    break  # the socket failed; the next pump tries again
                if got is None:
                    break
                data, addr = got
                if link is self.server:
                    if addr is not None:
                        self._learn(addr, data)
                    self.stats.down += 1
                    for inner in self.up:
                        inner.write(data)
                else:
                    self.stats.up += 1
                    for target in self._destinations(data):
                        self.server.send_to(data, target)  # replies come back here
        self.stats.peers = list(self.peers)
        self.stats.send_errors = sum(link.send_errors for link in links)

    def _destinations(self, data: bytes) -> list[Address]:
        """Everyone, or, for a message addressed to a system heard here, its addresses."""
        everyone = [*self.peers, *self.outs]
        target = self.targets.target_system(data)
        if target is not None:
            mine = [a for a in self.systems.get(target, ()) if a in everyone]
            if mine:
                return mine
        return everyone

    def close(self) -> None:
        self.server.close()
        for link in self.up:
            link.close()


# --- the processes (I/O) --------------------------------------------------------------------
def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the session dies, even by SIGKILL."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _env() -> dict[str, str]:
    """Children import this very checkout, unbuffered."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(PACKAGE_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("NOTIFY_SOCKET", None)
    return env


class Running:
    def __init__(self, child: Child, popen: subprocess.Popen[bytes], log: Path | None) -> None:
        self.child = child
        self.popen = popen
        self.log = log

    def stop(self) -> int:
        """SIGTERM, then SIGKILL after STOP_GRACE_S; the exit code."""
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(STOP_GRACE_S)
        return int(self.popen.returncode)

    def tail(self, lines: int = 10) -> str:
        if self.log is None:
            return ""
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def start(child: Child, log_dir: Path) -> Running:
    linux = sys.platform.startswith("linux")
    if child.foreground:  # keeps the terminal; Ctrl-C reaches it as it reaches us
        popen = subprocess.Popen(child.argv, env=_env(),
                                 preexec_fn=_die_with_parent if linux else None)
        return Running(child, popen, None)
    log = log_dir / f"{child.name}.log"
    fh: IO[bytes] = open(log, "ab")  # noqa: SIM115 (the child owns it)
    try:
        popen = subprocess.Popen(child.argv, stdin=subprocess.DEVNULL, stdout=fh,
                                 stderr=subprocess.STDOUT, env=_env(), cwd=str(log_dir),
                                 start_new_session=True,
                                 preexec_fn=_die_with_parent if linux else None)
    finally:
        fh.close()
    return Running(child, popen, log)


# --- the command ----------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gcs-port", type=int, default=DEFAULT_GCS_PORT, metavar="PORT",
                   help="ground-station port on 127.0.0.1 (default %(default)s); several "
                        "ground stations may use it at once")
    p.add_argument("--out", action="append", default=[], metavar="HOST:PORT",
                   help="also send everything to a ground station listening there (as "
                        "MAVProxy's --out); repeatable")
    p.add_argument("--mavproxy", action="store_true",
                   help="also run MAVProxy on this terminal with the bimppi module loaded")
    p.add_argument("--mavproxy-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for MAVProxy (repeatable), e.g. --mavproxy-arg=--map")
    p.add_argument("--scenario", metavar="NAME|FILE", help="the SITL's scripted pilot")
    p.add_argument("--seed", type=int, default=0, help="the SITL's seed (default 0)")
    p.add_argument("--speedup", type=float, default=1.0, metavar="N",
                   help="simulated seconds per wall second (default 1)")
    p.add_argument("--sitl-config", metavar="FILE", help="the SITL's configuration")
    p.add_argument("--vehicle-config", metavar="YAML|NAME",
                   help="the companion's vehicle/controller configuration")
    p.add_argument("--config", metavar="YAML", help="the companion's settings file")
    p.add_argument("--log-dir", metavar="DIR",
                   help="children's logs and the companion's logs (default: a new "
                        "temporary folder, printed)")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("dev", help="SITL development session: vehicle + companion "
                                          "(+ MAVProxy), several ground stations",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)


def _fail(message: str) -> int:
    print(f"bimppi dev: {message}", file=sys.stderr, flush=True)
    return 2


def run(args: argparse.Namespace) -> int:
    try:
        outs = [parse_out(o) for o in args.out]
    except LinkError as exc:
        return _fail(str(exc))
    if not 0 < args.gcs_port < 65536:
        return _fail(f"--gcs-port must be 1..65535, got {args.gcs_port}")
    if not args.speedup > 0:
        return _fail(f"--speedup must be > 0, got {args.speedup}")
    if args.mavproxy:
        try:
            import MAVProxy  # noqa: F401
        except ModuleNotFoundError:
            return _fail("--mavproxy: MAVProxy is not installed "
                         "(pip install 'bimppi-link[mavproxy]')")
    ports = Ports(args.gcs_port, free_udp_port(), free_udp_port(), free_udp_port())
    try:
        router = Router(ports.gcs, [ports.sitl_gcs, ports.companion_gcs], outs)
    except OSError as exc:
        return _fail(str(exc.strerror))
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix="bimppi-dev-"))
    try:
        (log_dir / "companion").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        router.close()
        return _fail(f"cannot create --log-dir {log_dir}: {exc.strerror}")
    log_dir = log_dir.resolve()
    stop = False

    def on_signal(signum: int, frame: Any) -> None:
        del signum, frame
        nonlocal stop
        stop = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    running: list[Running] = []
    code = 0
    try:
        for child in children(args, ports, log_dir):
            running.append(start(child, log_dir))
        for line in banner(ports, outs, [(r.child.name, r.popen.pid) for r in running],
                           log_dir):
            print(line, flush=True)
        while not stop:
            router.pump(0.1)
            ended = next((r for r in running if r.popen.poll() is not None), None)
            if ended is not None:
                if ended.child.foreground:  # the user quit MAVProxy: the session ends
                    break
                print(f"bimppi dev: {ended.child.name} exited with code "
                      f"{ended.popen.returncode}; stopping the session. Its log "
                      f"({ended.log}) ends:\n{ended.tail()}", file=sys.stderr, flush=True)
                code = 1
                break
    finally:
        for r in reversed(running):
            rc = r.stop()
            print(f"bimppi dev: {r.child.name} stopped (exit code {rc})", flush=True)
        router.close()
        for s, h in old.items():
            signal.signal(s, h)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bimppi dev", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))

