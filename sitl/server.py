"""The thin MAVLink shell around SimVehicle: two UDP links (companion, GCS), message
intervals per link, command handling and pacing of simulated time against the wall clock.

MAVLink 2, sysid S (default 1), compid 1, MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA.
A `udpin:` link learns its peers from their valid packets and sends nothing before; the
companion's link has one peer (the last sender), a ground-station link up to MAX_PEERS,
each getting every message while commands are answered to the peer that sent them (as
mavlink-router does). A `udpout:` link sends to the given address from the start. Every
input survives garbage: undecodable datagrams, bad CRCs, unknown ids and non-finite numbers
are counted, never fatal.
"""

from __future__ import annotations

import gc
import math
import select
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from bimppi_link import texts
from bimppi_link.accounting import InputCounts, reason_of
from bimppi_link.link.endpoint import Endpoint, parse_url
from bimppi_link.link.hot_codec import attitude_encoder
from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    ARM_DISARM_FORCE,
    ATTITUDE_RATE_HZ_DEFAULT,
    AUTOPILOT_COMPID,
    DEFAULT_GCS_SYSID,
    HEARTBEAT_PERIOD_S,
    INSP_TMO_MS_DEFAULT,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_DO_SET_SERVO,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_CRITICAL,
    MAV_TYPE_QUADROTOR,
    MSG_ACTUATOR_CONTROL_TARGET,
    MSG_ATTITUDE,
    MSG_HEARTBEAT,
    MSG_RC_CHANNELS,
    MSG_SERVO_OUTPUT_RAW,
    MSG_SET_MODE,
    NV_FRAMES_ACCEPTED,
    RC_CHANNELS_RATE_HZ_DEFAULT,
    SERVO_OUTPUT_RATE_HZ_DEFAULT,
    TEXT_STREAM_LOST,
    TEXT_STREAM_RESUMED,
    CopterMode,
    FrameRejection,
    nv_rejection_name,
)

from .camera import Camera
from .params import ParamStore, param_id
from .sim import SimVehicle

MSG_LOCAL_POSITION_NED = 32
MSG_NAMED_VALUE_INT = 252
MSG_SYS_STATUS = 1
MAV_CMD_DO_SET_MODE_FLAG = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
COUNTER_PERIOD_US = 1_000_000

# msg id -> default interval (us); -1 = off until requested
DEFAULT_INTERVALS_US = {
    MSG_ATTITUDE: round(1e6 / ATTITUDE_RATE_HZ_DEFAULT),
    MSG_RC_CHANNELS: round(1e6 / RC_CHANNELS_RATE_HZ_DEFAULT),
    MSG_SERVO_OUTPUT_RAW: round(1e6 / SERVO_OUTPUT_RATE_HZ_DEFAULT),
    MSG_NAMED_VALUE_INT: COUNTER_PERIOD_US,
    MSG_LOCAL_POSITION_NED: -1,
    MSG_SYS_STATUS: -1,
}
STREAMABLE = set(DEFAULT_INTERVALS_US) | {MSG_ACTUATOR_CONTROL_TARGET, MSG_HEARTBEAT}


# Ground stations one udpin port serves at once; a new one beyond that replaces the one
# heard from least recently (a restarted GCS comes back from a new port).
MAX_PEERS = 8
Address = tuple[str, int]


class LinkError(Exception):
    """A link could not be opened (port taken, bad URL): exit 2 with this message."""


def parse_out(text: str) -> tuple[str, int]:
    """An `--out` target: HOST:PORT, or udp:/udpout:HOST:PORT (MAVProxy's `--out udp:`
    sends, so here it means udpout too), read by the endpoint's one URL parser."""
    scheme, _, rest = text.partition(":")
    address = rest if scheme in ("udp", "udpout") else text
    try:
        if address.count(":") != 1:
            raise ValueError(f"{address!r} is not HOST:PORT")
        url = parse_url("udpout:" + address)
    except ValueError as exc:
        raise LinkError(f"--out {text!r}: expected HOST:PORT (or udpout:HOST:PORT): "
                        f"{exc}") from None
    return url.host, url.port


class UdpLink:
    """One MAVLink 2 UDP link (bimppi_link's Endpoint, which parses the URL, opens, receives
    and counts) with its own message intervals and peers."""

    def __init__(self, name: str, url: str, sysid: int, tick_us: int,
                 max_peers: int = 1) -> None:
        """`max_peers`: how many senders a udpin link serves at once (1: the last one)."""
        if max_peers < 1:
            raise ValueError(f"max_peers must be >= 1, got {max_peers}")
        self.name = name
        self.url = url
        try:  # peers are managed here, not by the endpoint (learn, reply_to)
            self.endpoint = Endpoint(url, sysid=sysid, compid=AUTOPILOT_COMPID, name=name,
                                     learn_peers=False)
        except OSError as exc:  # the message names the link, its URL and the reason
            raise LinkError(str(exc)) from None
        if self.endpoint.parsed.scheme not in ("udpin", "udpout"):
            self.endpoint.close()
            raise LinkError(f"{self.endpoint.label}: the SITL vehicle speaks UDP only "
                            "(udpin:HOST:PORT or udpout:HOST:PORT)")
        self.fd = self.endpoint.fd
        self.sock = self.endpoint.sock
        self.max_peers = max_peers
        self.peers: list[Address] = list(self.endpoint.peers)  # least recently heard first
        self._reply_to: Address | None = None
        self.mav = self.endpoint.mav
        self.mav.file = self  # sent to self.peers (or the one replied to) only
        self.encode_attitude = attitude_encoder(self.mav).encode  # pymavlink's bytes, faster
        self.tick_us = tick_us
        self.intervals = dict(DEFAULT_INTERVALS_US)
        self.echo_interval: int | None = None  # None: tied to SERVO_OUTPUT_RAW
        self.next_due: dict[int, int] = {}

    @property
    def peer(self) -> Address | None:
        """The peer heard from last (None before any)."""
        return self.peers[-1] if self.peers else None

    def learn(self, addr: Address) -> bool:
        """A valid packet came from `addr`: True if it is a new peer."""
        if addr in self.peers:
            self.peers.remove(addr)
            self.peers.append(addr)
            return False
        self.peers.append(addr)
        del self.peers[:-self.max_peers]
        return True

    @contextmanager
    def reply_to(self, addr: Address) -> Iterator[None]:
        """What is sent inside goes to `addr` only (an answer to the peer that asked)."""
        self._reply_to = addr
        try:
            yield
        finally:
            self._reply_to = None

    # file-like for MAVLink.send
    def write(self, buf: bytes) -> None:
        for peer in (self.peers if self._reply_to is None else [self._reply_to]):
            self.endpoint.send_to(buf, peer)

    @property
    def send_errors(self) -> int:
        return self.endpoint.send_errors

    @property
    def inputs(self) -> InputCounts:
        """Every datagram counted by outcome (docs/sitl.md)."""
        return self.endpoint.inputs

    def receive(self) -> list[tuple[object, tuple[str, int]]]:
        """The valid messages of up to 256 waiting datagrams, with their senders."""
        out: list[tuple[object, tuple[str, int]]] = []
        for _ in range(256):
            try:
                msgs = self.endpoint.recv_datagram()
            except OSError:
                break
            if msgs is None:
                break
            addr = self.endpoint.sender
            out.extend((m, addr) for m in msgs if reason_of(m) is None)
        return out

    def set_interval(self, msg_id: int, interval_us: float, now_us: int) -> int:
        if msg_id not in STREAMABLE or msg_id == MSG_HEARTBEAT:
            return MAV_RESULT_DENIED if msg_id != MSG_HEARTBEAT else MAV_RESULT_ACCEPTED
        if not math.isfinite(interval_us):
            return MAV_RESULT_DENIED
        if msg_id == MSG_ACTUATOR_CONTROL_TARGET:
            # as ArduCopter ("No ap_message for mavlink id (140)"): the echo goes with
            # SERVO_OUTPUT_RAW, at its rate (docs/firmware.md, parity list)
            return MAV_RESULT_DENIED
        if interval_us < 0:
            value = -1
        elif interval_us == 0:
            value = DEFAULT_INTERVALS_US[msg_id]
        else:
            value = max(int(interval_us), self.tick_us)  # at most once per loop
        self.intervals[msg_id] = value
        self.next_due[msg_id] = now_us
        return MAV_RESULT_ACCEPTED

    def due(self, msg_id: int, interval: int, now_us: int) -> bool:
        if interval < 0 or not self.peers:
            return False
        nxt = self.next_due.get(msg_id)
        if nxt is None or now_us >= nxt:
            # keep the phase but never queue a backlog
            base = now_us if nxt is None or now_us - nxt >= interval else nxt
            self.next_due[msg_id] = base + interval
            return True
        return False

    def close(self) -> None:
        self.endpoint.close()


@dataclass(frozen=True)
class PayloadOutput:
    """A relay or servo command the autopilot obeyed (a job's payload)."""

    command: int  # MAV_CMD_DO_SET_RELAY or MAV_CMD_DO_SET_SERVO
    number: int  # the relay instance or the servo output
    value: int  # 0/1 for a relay, the PWM for a servo
    t_us: int
    phi_rad: float  # true roll about the pipe, unwrapped


@dataclass
class ServerStats:
    received: int = 0
    garbage: int = 0
    handler_errors: int = 0
    by_type: dict[str, int] = field(default_factory=dict)


# Lock-step: while the companion streams, every ATTITUDE sample it gets must be answered by
# a frame before simulated time goes on (as ArduPilot's JSON backend waits for its physics).
# "Streams" = a valid frame arrived within this much simulated time.
LOCKSTEP_ENGAGED_US = 50_000
# At most this many ticks in one catch-up burst, then the pacing is looked at again.
MAX_BURST_TICKS = 2000


class Server:
    def __init__(self, vehicle: SimVehicle, links: list[UdpLink], speedup: float = 1.0,
                 duration_s: float | None = None,
                 on_tick: Callable[[SimVehicle], None] | None = None,
                 log: Callable[[str], None] | None = None,
                 lockstep_wait_s: float | None = None,
                 params: ParamStore | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        """`params`: the firmware's parameters (default: as booted from the frame's file
        and the vehicle's configuration, sitl/params.py). `lockstep_wait_s`: None =
        wall-clock pacing only; else, while the companion streams, wait up to this many
        wall seconds for its answer to each ATTITUDE sample before simulating on (a
        companion that stalls then makes no HOLD: its host's load cannot show in the
        flight). The speedup stays the upper bound of the pace. `clock`: the wall clock
        (seconds) that paces `run`."""
        self.v = vehicle
        self.ap = vehicle.autopilot
        self.links = links
        self.speedup = speedup
        self.end_us = None if duration_s is None else vehicle.t_us + round(duration_s * 1e6)
        self.on_tick = on_tick
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.stop = False
        self.stats = ServerStats()
        self._hb_next = 0
        self._socks = [link.fd for link in links]
        self._by_sock = {link.fd: link for link in links}
        self.lockstep_wait_s = lockstep_wait_s
        self.clock = clock
        # the companion's link: the one named so, else the first (sitl.cli's order)
        self._companion = next((k for k in links if k.name == "companion"),
                               links[0] if links else None)
        self._awaiting_answer = False  # an ATTITUDE went to the streaming companion
        # A wait that timed out (the companion stopped or died): no more waits until it
        # answers again, or every sample of its last 50 ms would cost a whole wait.
        self._lockstep_released = False
        self.lockstep_waits = 0  # samples whose answer was waited for
        self.lockstep_timeouts = 0  # ... and did not come in lockstep_wait_s
        # HOLD/resume texts are what the companion acts on: never suppressed (they follow
        # the stream's timeouts, not the input rate).
        self._texts = texts.TextLimiter(exempt=(TEXT_STREAM_LOST, TEXT_STREAM_RESUMED))
        self._text_id = 0
        self.params = params if params is not None else \
            ParamStore.boot_with_frame_file(self.ap.cfg)
        self.params.apply_to(self.ap)
        self._param_news: list[int] = []  # indices set since the last emit: to every link
        self.camera = Camera(self.ap.sysid, self.log)  # the payload component, sitl/camera.py
        # A job's relay or servo payload (docs/jobs.md): every accepted command, recorded
        # with the true unwrapped roll.
        self.payload_outputs: list[PayloadOutput] = []

    # --- input --------------------------------------------------------------------------
    def poll(self, timeout: float = 0.0) -> None:
        try:
            ready, _, _ = select.select(self._socks, [], [], timeout)
        except InterruptedError:
            return
        for sock in ready:
            self.serve(self._by_sock[sock])

    def serve(self, link: UdpLink) -> None:
        """Everything queued on `link` (poll's work for one ready socket)."""
        for msg, addr in link.receive():
            self._handle(link, msg, addr)
        self._garbage()

    def _garbage(self) -> None:
        """MAV_BAD: datagrams dropped on every link (by reason in link.inputs) plus messages
        whose handler failed."""
        self.stats.garbage = sum(link.inputs.dropped_total for link in self.links) \
            + self.stats.handler_errors
        self.ap.stream.counters.garbage = self.stats.garbage

    def input_counts(self) -> InputCounts:
        total = InputCounts()
        for link in self.links:
            total = total.add(link.inputs)
        total.handler_errors = self.stats.handler_errors
        return total

    def _handle(self, link: UdpLink, msg: object, addr: tuple[str, int]) -> None:
        mtype = msg.get_type()  # type: ignore[attr-defined]  # receive() passes decoded only
        if link.learn(addr):
            self.log(f"sitl: {link.name} link peer {addr[0]}:{addr[1]}")
            with link.reply_to(addr):
                self._heartbeat(link)
        self.stats.received += 1
        self.stats.by_type[mtype] = self.stats.by_type.get(mtype, 0) + 1
        try:
            with link.reply_to(addr):  # answers go to the sender only
                self._dispatch(link, mtype, msg)
        except Exception as exc:  # a bad message must not stop the vehicle
            self.stats.handler_errors += 1
            self._garbage()
            self.log(f"sitl: dropped a {mtype}: {exc!r}")

    def _gcs_traffic(self, mtype: str, m: object) -> bool:
        """What ArduPilot counts as its GCS being there (sysid_mygcs_seen): a HEARTBEAT,
        an RC_CHANNELS_OVERRIDE or a MANUAL_CONTROL for us, from the GCS's system id."""
        if m.get_srcSystem() != DEFAULT_GCS_SYSID:  # type: ignore[attr-defined]
            return False
        if mtype == "HEARTBEAT":
            return True
        if mtype == "RC_CHANNELS_OVERRIDE":
            return m.target_system in (0, self.ap.sysid)  # type: ignore[attr-defined]
        if mtype == "MANUAL_CONTROL":
            return m.target == self.ap.sysid  # type: ignore[attr-defined]
        return False

    def _dispatch(self, link: UdpLink, mtype: str, msg: object) -> None:
        m = msg
        t = self.v.t_us
        ap = self.ap
        if self._gcs_traffic(mtype, m):
            ap.gcs_seen(t)
        if mtype == "SET_ACTUATOR_CONTROL_TARGET":
            ap.on_frame(t, m.target_system, m.target_component, m.group_mlx,  # type: ignore
                        m.time_usec, list(m.controls),  # type: ignore[attr-defined]
                        (m.get_srcSystem(), m.get_srcComponent()))  # type: ignore
            if link is self._companion:
                self._awaiting_answer = False
                self._lockstep_released = False
        elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if self.camera.addressed(m):
                self.camera.command(link, m, self.v)
                return
            if m.target_system not in (0, ap.sysid) or \
                    m.target_component not in (0, AUTOPILOT_COMPID):  # type: ignore
                return
            params = [m.param1, m.param2, m.param3, m.param4]  # type: ignore[attr-defined]
            result = self._command(link, m.command, params)  # type: ignore[attr-defined]
            link.mav.command_ack_send(m.command, result, 0, 0,  # type: ignore[attr-defined]
                                      m.get_srcSystem(), m.get_srcComponent())  # type: ignore
        elif mtype == "SET_MODE":
            if m.target_system != ap.sysid:  # type: ignore[attr-defined]
                return
            result, _ = ap.set_mode(int(m.custom_mode), t)  # type: ignore[attr-defined]
            link.mav.command_ack_send(MSG_SET_MODE, result, 0, 0, m.get_srcSystem(),  # type: ignore
                                      m.get_srcComponent())  # type: ignore[attr-defined]
        elif mtype == "RC_CHANNELS_OVERRIDE":
            if m.target_system not in (0, ap.sysid):  # type: ignore[attr-defined]
                return
            values = [getattr(m, f"chan{i}_raw") for i in range(1, 19)]
            ap.rc_override(t, values)
        elif mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if m.target_system == ap.sysid and \
                    m.target_component in (0, AUTOPILOT_COMPID):  # type: ignore[attr-defined]
                self._param_message(link, mtype, m)
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if m.target_system not in (0, ap.sysid):  # type: ignore[attr-defined]
                return
            x, y, z = float(m.x), float(m.y), float(m.z)  # type: ignore[attr-defined]
            if all(math.isfinite(c) for c in (x, y, z)):
                ap.set_guided_target((x, -y, -z))

    def _param_message(self, link: UdpLink, mtype: str, m: object) -> None:
        """The parameter protocol (sitl/params.py has the store and its rules)."""
        params = self.params
        if mtype == "PARAM_REQUEST_LIST":
            for index in range(len(params)):
                self._param_value(link, index)
            return
        if mtype == "PARAM_REQUEST_READ":
            index = int(m.param_index)  # type: ignore[attr-defined]
            found = params.index(param_id(m.param_id)) if index < 0 \
                else index if index < len(params) else None  # type: ignore[attr-defined]
            if found is not None:
                self._param_value(link, found)
            return
        name = param_id(m.param_id)  # type: ignore[attr-defined]
        if params.set(name, float(m.param_value)):  # type: ignore[attr-defined]
            params.apply_to(self.ap)
            index = params.index(name)
            assert index is not None
            self._param_news.append(index)

    def _param_value(self, link: UdpLink, index: int) -> None:
        params = self.params
        name = params.names[index]
        link.mav.param_value_send(name.encode(), params.get(name), params.specs[name].type,
                                  len(params), index)

    def _command(self, link: UdpLink, command: int, p: list[float]) -> int:
        ap = self.ap
        t = self.v.t_us
        if not all(math.isfinite(x) for x in p[:2]):
            return MAV_RESULT_DENIED
        if command == MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return MAV_RESULT_DENIED
            force = round(p[1]) == ARM_DISARM_FORCE
            why = self.params.prearm_failure() or ap.prearm_failure()
            if p[0] == 1.0 and not ap.armed and not force and why is not None:
                ap.text(MAV_SEVERITY_CRITICAL, f"PreArm: {why}")  # forcing skips checks
                return MAV_RESULT_FAILED
            result, _ = ap.arm(p[0] == 1.0, t, force=force)
            return result
        if command == MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & MAV_CMD_DO_SET_MODE_FLAG:
                ap.text(4, "Mode change failed: param1 lacks CUSTOM_MODE_ENABLED")
                return MAV_RESULT_FAILED
            result, _ = ap.set_mode(int(p[1]), t)
            return result
        if command in (MAV_CMD_DO_SET_RELAY, MAV_CMD_DO_SET_SERVO):
            return self._payload_output(command, p)
        if command == MAV_CMD_SET_MESSAGE_INTERVAL:
            return link.set_interval(int(p[0]), p[1], t)
        if command == MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0])
            if msg_id not in STREAMABLE:
                return MAV_RESULT_DENIED
            self._send_one(link, msg_id)
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_UNSUPPORTED

    def _payload_output(self, command: int, p: list[float]) -> int:
        """DO_SET_RELAY (param1 relay, param2 0 off / 1 on) or DO_SET_SERVO (param1 output,
        param2 PWM): accepted and recorded; the vehicle has nothing on those outputs."""
        number, value = p[0], p[1]
        relay = command == MAV_CMD_DO_SET_RELAY
        if number != int(number) or value != int(value) or number < 0 \
                or (relay and value not in (0.0, 1.0)) or (not relay and not 0 < value < 3000):
            return MAV_RESULT_DENIED
        phys = self.v.physics
        out = PayloadOutput(command, int(number), int(value), phys.t_us, phys.roll_unwrapped)
        self.payload_outputs.append(out)
        what = "relay" if relay else "servo"
        self.log(f"sitl: [{out.t_us / 1e6:9.3f}] {what} {out.number} set to {out.value} at "
                 f"roll {math.degrees(out.phi_rad):.2f} deg")
        return MAV_RESULT_ACCEPTED

    # --- output -------------------------------------------------------------------------
    def _heartbeat(self, link: UdpLink) -> None:
        ap = self.ap
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED \
            | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if ap.mode in (CopterMode.GUIDED,):
            base |= MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        link.mav.heartbeat_send(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, base, ap.mode,
                                MAV_STATE_ACTIVE if ap.armed else MAV_STATE_STANDBY)

    def _send_one(self, link: UdpLink, msg_id: int) -> None:
        v = self.v
        t = v.t_us
        ms = t // 1000
        mav = link.mav
        if msg_id == MSG_HEARTBEAT:
            self._heartbeat(link)
        elif msg_id == MSG_ATTITUDE:
            e = v.estimate
            link.write(link.encode_attitude(ms, e.roll, e.pitch, e.yaw, e.rollspeed,
                                            e.pitchspeed, e.yawspeed))
        elif msg_id == MSG_RC_CHANNELS:
            rc = self.ap.channels()
            mav.rc_channels_send(ms, 16, *rc[:18], 255)
        elif msg_id == MSG_SERVO_OUTPUT_RAW:
            o = self.ap.outputs
            mav.servo_output_raw_send(t & 0xFFFFFFFF, 0, o[0], o[1], o[2], o[3], 0, 0, 0, 0)
        elif msg_id == MSG_ACTUATOR_CONTROL_TARGET:
            self._echo(link)
        elif msg_id == MSG_NAMED_VALUE_INT:
            self._counters(link)
        elif msg_id == MSG_LOCAL_POSITION_NED:
            e = v.estimate
            px, py, pz = e.position
            vx, vy, vz = e.velocity
            mav.local_position_ned_send(ms, px, -py, -pz, vx, -vy, -vz)
        elif msg_id == MSG_SYS_STATUS:
            # voltage_battery in mV (uint16), no current or remaining measured
            mv = min(max(round(self.ap.battery_voltage * 1000), 0), 0xFFFF)
            mav.sys_status_send(0, 0, 0, 0, mv, -1, -1, 0, 0, 0, 0, 0, 0)

    def _echo(self, link: UdpLink) -> None:
        ap = self.ap
        time_usec, group, controls = ap.stream.echo(self.v.t_us, ap.mode == CopterMode.INSPECT,
                                                    ap.armed, ap.outputs)
        link.mav.actuator_control_target_send(time_usec, group, controls)

    def _counters(self, link: UdpLink) -> None:
        c = self.ap.stream.counters
        ms = self.v.t_us // 1000
        mav = link.mav
        mav.named_value_int_send(ms, NV_FRAMES_ACCEPTED.encode(), c.accepted)
        for r in FrameRejection:
            mav.named_value_int_send(ms, nv_rejection_name(r).encode(), c.rejected[r])
        mav.named_value_int_send(ms, b"MAV_BAD", c.garbage)
        for name, value in self.input_counts().named_values("MAV_"):
            mav.named_value_int_send(ms, name.encode(), value)

    def statustext(self, severity: int, text: str) -> None:
        """To every link (as ArduPilot), rate-limited per kind by simulated time and chunked
        when longer than one STATUSTEXT (bimppi_link/texts.py)."""
        sent = self._texts.admit(text, self.v.t_us / 1e6)
        if sent is None:
            return
        self._text_id = texts.next_text_id(self._text_id)
        for chunk, text_id, seq in texts.chunks(sent, self._text_id):
            for link in self.links:
                link.mav.statustext_send(severity, chunk, text_id, seq)

    def _emit(self, streams: bool = True) -> None:
        """Texts, events and parameter news; then, if `streams`, the periodic streams."""
        t = self.v.t_us
        ap = self.ap
        for sev, text in ap.drain_texts():
            self.statustext(sev, text)
            self.log(f"sitl: [{t / 1e6:9.3f}] {text}")
        for event in self.v.physics.drain_events():
            self.log(f"sitl: [{t / 1e6:9.3f}] physics: {event}")
        for index in self._param_news:  # a set is news for every ground station
            for link in self.links:
                self._param_value(link, index)
        self._param_news.clear()
        if not streams:
            return  # each stream keeps its phase: due again at the next tick that sends
        hb = ap.mode_changed or t >= self._hb_next
        if hb:
            ap.mode_changed = False
            self._hb_next = t + round(HEARTBEAT_PERIOD_S * 1e6)
        for link in self.links:
            if not link.peers:
                continue
            if hb:
                self._heartbeat(link)
            iv = link.intervals
            if link.due(MSG_ATTITUDE, iv[MSG_ATTITUDE], t):
                self._send_one(link, MSG_ATTITUDE)
                if link is self._companion and self._companion_streams(t):
                    self._awaiting_answer = True
            servo = link.due(MSG_SERVO_OUTPUT_RAW, iv[MSG_SERVO_OUTPUT_RAW], t)
            if servo:
                self._send_one(link, MSG_SERVO_OUTPUT_RAW)
            if link.echo_interval is None:
                if servo:
                    self._echo(link)
            elif link.due(MSG_ACTUATOR_CONTROL_TARGET, link.echo_interval, t):
                self._echo(link)
            for mid in (MSG_RC_CHANNELS, MSG_NAMED_VALUE_INT, MSG_LOCAL_POSITION_NED,
                        MSG_SYS_STATUS):
                if link.due(mid, iv[mid], t):
                    self._send_one(link, mid)

    # --- the loop -----------------------------------------------------------------------
    def _companion_streams(self, t_us: int) -> bool:
        last = self.ap.stream.last_valid_us
        return self.lockstep_wait_s is not None and not self._lockstep_released \
            and last is not None and t_us - last <= LOCKSTEP_ENGAGED_US

    def _await_answer(self) -> None:
        """Lock-step: hold simulated time until the companion answered the last sample."""
        self.lockstep_waits += 1
        assert self.lockstep_wait_s is not None
        deadline = self.clock() + self.lockstep_wait_s
        while self._awaiting_answer and not self.stop:
            left = deadline - self.clock()
            if left <= 0.0:
                self.lockstep_timeouts += 1
                self._lockstep_released = True
                break
            self.poll(min(left, 0.01))
        self._awaiting_answer = False

    def step(self, streams: bool = True) -> None:
        if self.on_tick is not None:
            self.on_tick(self.v)
        self.v.tick()
        self._emit(streams)
        if self.end_us is not None and self.v.t_us >= self.end_us:
            self.stop = True

    def run(self) -> int:
        gc.collect()
        gc.freeze()  # long-lived objects out of the collector's scans: no loop stalls
        tick_us = self.v.tick_us
        rate = self.speedup * 1e6  # simulated us per wall second
        # At most this much simulated time is caught up in one burst after a host stall; the
        # rest is dropped (simulated time slows). Kept well under INSP_TMO_MS, or a stalled
        # host would make the vehicle HOLD although the companion never stopped streaming.
        max_lag_us = min(20_000, INSP_TMO_MS_DEFAULT * 1000 // 5)
        wall0 = self.clock()
        sim0 = self.v.t_us
        self._emit()
        while not self.stop:
            now = self.clock()
            target = sim0 + (now - wall0) * rate
            if target - self.v.t_us > max_lag_us:
                # The machine cannot keep up: drop the debt (simulated time stays right).
                sim0 = self.v.t_us + max_lag_us
                wall0 = now
                target = sim0
            n = 0
            while self.v.t_us + tick_us <= target and not self.stop and n < MAX_BURST_TICKS:
                self.poll(0.0)
                if self._awaiting_answer:
                    self._await_answer()  # the wall time spent is a stall: not caught up
                    if self.v.t_us + tick_us > sim0 + (self.clock() - wall0) * rate:
                        break
                # Behind the wall clock the ticks run back to back; their streams go out
                # once, from the burst's last tick (as an autopilot loop that ran late sends
                # one ATTITUDE, never two at once for its companion to choose between).
                # Lock-step never bursts: there every sample goes out.
                last_of_burst = self.lockstep_wait_s is not None or n + 1 >= MAX_BURST_TICKS \
                    or self.v.t_us + 2 * tick_us > target
                self.step(streams=last_of_burst)
                n += 1
            if self.stop:
                break
            next_wall = wall0 + (self.v.t_us + tick_us - sim0) / rate
            self.poll(max(0.0, min(0.05, next_wall - self.clock())))
        return 0

    def close(self) -> None:
        for link in self.links:
            link.close()


__all__ = ["ACTUATOR_GROUP", "MAX_PEERS", "LinkError", "Server", "UdpLink", "parse_out"]
