"""One MAVLink endpoint for every program here: the companion, the SITL vehicle, the ground
station and the demo. URL parsing, opening, receiving, sending and reconnecting live here
once; pymavlink still parses and encodes everything (bar the hot path, hot_codec.py).

URLs (`parse_url`): `udpin:HOST:PORT` / `udp:HOST:PORT` (we listen; an empty HOST is every
interface), `udpout:HOST:PORT` (we send first), `tcp:HOST:PORT` (we connect), `tcpin:HOST:PORT`
(we accept one peer at a time), `serial:DEVICE[:BAUD]` or a bare device path.

Receiving: `recv_datagram()` returns the messages of one datagram (a UDP link) or of the bytes
waiting (a byte stream), or None when nothing is waiting. It asks poll(2) first, so draining a
link costs one receive per datagram and never a receive that fails for want of data.

Byte streams (serial, tcp) that fail are reopened with back-off: a serial device that
disappears and comes back, an autopilot whose TCP port restarts. The endpoint's `fd` stays the
same number throughout (a placeholder that never becomes readable stands in while the link is
down), so a select loop built once keeps working.

Every error names the endpoint: `autopilot link udpin:0.0.0.0:14551: cannot listen: address
already in use` (a LinkError, an OSError).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import select
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..accounting import (
    PARSE_ERROR_REASON,
    TRUNCATED_REASON,
    InputCounts,
    reason_of,
    reset_parser,
)
from .hot_codec import decode_attitude

log = logging.getLogger("bimppi.link")

SCHEMES = ("udp", "udpin", "udpout", "tcp", "tcpin", "serial")
LISTEN_ANY = "0.0.0.0"  # an empty host on a listening URL, as pymavlink and MAVProxy read it
DEFAULT_BAUD = 115200
UDP_PEER_TIMEOUT_S = 5.0  # a udpin peer silent this long is forgotten (one is always kept)
UDP_RCVBUF = 1 << 20  # room for bursts at 400 Hz plus telemetry
REOPEN_FIRST_S = 0.1  # back-off of a byte stream that failed: first retry ...
REOPEN_MAX_S = 2.0  # ... doubling up to this
TCP_CONNECT_TIMEOUT_S = 1.0
STREAM_READ = 4096
SEND_ERRORS_LOGGED_EVERY = 1000


class LinkError(OSError):
    """A link that cannot be opened or used; the message names its URL."""

    def __init__(self, label: str, what: str, cause: BaseException | None = None) -> None:
        """`label`: the endpoint (`autopilot link udpin:0.0.0.0:14551`, or just the URL)."""
        detail = ""
        if isinstance(cause, OSError) and cause.strerror:
            detail = f": {cause.strerror[0].lower()}{cause.strerror[1:]}"
        elif cause is not None:
            detail = f": {cause}"
        code = cause.errno if isinstance(cause, OSError) and cause.errno else 0
        super().__init__(code, f"{label}: {what}{detail}")

    def __str__(self) -> str:
        return str(self.strerror)


@dataclass(frozen=True)
class Url:
    scheme: str  # one of SCHEMES, with "udp" read as "udpin"
    address: str  # HOST:PORT, or a device path
    baud: int | None = None

    @property
    def host(self) -> str:
        return self.address.rpartition(":")[0]

    @property
    def port(self) -> int:
        return int(self.address.rpartition(":")[2])

    @property
    def listens(self) -> bool:
        return self.scheme in ("udpin", "tcpin")

    @property
    def speaks_first(self) -> bool:
        """We must send before the peer can know where we are (udpout, tcp, serial)."""
        return self.scheme in ("udpout", "tcp", "serial")

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial:{self.address}" + (f":{self.baud}" if self.baud else "")
        return f"{self.scheme}:{self.address}"


def parse_url(url: str) -> Url:
    """udp:|udpin:|udpout:|tcp:|tcpin:HOST:PORT, serial:DEVICE[:BAUD] or a bare /dev path.

    `udp:` listens (as MAVProxy's udp:). Raises ValueError naming what is wrong.
    """
    if not isinstance(url, str) or not url.strip():
        raise ValueError("empty MAVLink URL")
    url = url.strip()
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        url = "serial:" + url
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in SCHEMES:
        raise ValueError(f"MAVLink URL {url!r}: scheme must be one of {', '.join(SCHEMES)}")
    if scheme == "serial":
        device, _, baud = rest.rpartition(":") if rest.rsplit(":", 1)[-1].isdigit() \
            else (rest, "", "")
        if not device:
            raise ValueError(f"MAVLink URL {url!r}: no serial device")
        if baud and int(baud) <= 0:
            raise ValueError(f"MAVLink URL {url!r}: baud must be positive")
        return Url("serial", device, int(baud) if baud else None)
    host, _, port = rest.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"MAVLink URL {url!r}: needs HOST:PORT with a port in 1..65535")
    if scheme in ("udpout", "tcp") and not host:
        raise ValueError(f"MAVLink URL {url!r}: needs a host")
    return Url("udpin" if scheme == "udp" else scheme, f"{host or LISTEN_ANY}:{port}")


class Endpoint:
    """One MAVLink 2 link speaking as (sysid, compid).

    `mav` is the link's pymavlink encoder/parser (it writes through `write`); `inputs`
    counts every datagram by outcome (accounting.py). `hot_attitude` decodes an unsigned
    ATTITUDE datagram with hot_codec instead of pymavlink (the companion's autopilot link).
    `learn_peers` False: a udpin link does not pick its peers itself (the caller sends with
    `send_to`, to the datagram's `sender` for instance).
    """

    def __init__(self, url: str, *, sysid: int, compid: int, name: str = "",
                 baud: int = DEFAULT_BAUD, hot_attitude: bool = False,
                 peer_timeout_s: float = UDP_PEER_TIMEOUT_S, learn_peers: bool = True) -> None:
        self.name = name
        try:
            self.parsed = parse_url(url)
        except ValueError as exc:
            raise LinkError(f"{name} link" if name else "link", str(exc)) from None
        self.url = str(self.parsed)
        self.mav: Any = mavlink2.MAVLink(self, sysid, compid)
        self.mav.robust_parsing = True
        self.inputs = InputCounts()
        self.hot_attitude = hot_attitude
        self.send_errors = 0
        self.learn_peers = learn_peers
        self.sender: tuple[str, int] | None = None  # where the last datagram came from
        self.on_peer: Callable[[tuple[str, int]], None] | None = None  # a new udpin peer
        self._pending: deque[Any] = deque()
        self.label = f"{name} link {self.url}" if name else self.url
        self._transport = _open_transport(self.parsed, baud, self.label, peer_timeout_s)
        self.fd: int = self._transport.fd
        if self._transport.connected:
            log.info("%s: open (%s)", self.label, self._transport.how())

    # --- sending --------------------------------------------------------------------------
    def write(self, buf: bytes) -> None:
        """Send `buf` (what pymavlink's send calls). Never raises: a send that fails is
        counted in `send_errors` (a dead UDP peer, a serial device gone and being reopened)
        and logged, the first time and every SEND_ERRORS_LOGGED_EVERY-th, unless the link
        is down (its loss and reopening are logged already)."""
        if not self._transport.write(buf):
            self._send_failed()

    def send_to(self, buf: bytes, addr: tuple[str, int]) -> None:
        """A UDP link: send `buf` to `addr` only (counted as `write` counts)."""
        if not self._transport.send_to(buf, addr):
            self._send_failed()

    def _send_failed(self) -> None:
        self.send_errors += 1
        if self._transport.connected and self.send_errors % SEND_ERRORS_LOGGED_EVERY == 1:
            log.warning("%s: send failed (%s); %d so far", self.label,
                        getattr(self._transport, "last_error", "unknown"), self.send_errors)

    @property
    def peers(self) -> list[tuple[str, int]]:
        """Where a UDP link sends (learned udpin peers, or the udpout address)."""
        return list(getattr(self._transport, "peers", ()))

    @property
    def sock(self) -> socket.socket:
        """A UDP link's socket (its local address, socket options)."""
        sock = getattr(self._transport, "sock", None)
        if sock is None:
            raise AttributeError(f"{self.label}: not a UDP link")
        return sock

    @property
    def connected(self) -> bool:
        return self._transport.connected

    @property
    def reaches_a_peer(self) -> bool:
        """Whether a send now reaches anybody: not on a udpin link before its first valid
        input, nor on a stream link that is down or has no client yet."""
        return self._transport.connected and bool(getattr(self._transport, "peers", True))

    # --- receiving ------------------------------------------------------------------------
    def recv_datagram(self, readable: bool = False) -> list[Any] | None:
        """Every message of the next datagram (or of the bytes a stream has waiting); None
        when nothing is waiting. Invalid input comes back as BAD_DATA, counted in `inputs`.
        `readable`: the caller's select or poll just reported input (a UDP link then
        receives without asking poll first)."""
        got = self._transport.receive_readable() if readable else self._transport.receive()
        if got is None:
            return None
        data, addr = got
        self.sender = addr
        if not self._transport.datagrams:
            return self._parse_stream(data)
        msgs = self._parse_datagram(data)
        # None: the datagram held a valid message (only then may its sender become a peer)
        if self.inputs.datagram(msgs) is None and self.learn_peers \
                and self._transport.learn(addr) and self.on_peer is not None:
            self.on_peer(addr)
        return msgs

    def recv_raw(self) -> tuple[bytes, tuple[str, int] | None] | None:
        """The next datagram (or the bytes a stream has waiting) unparsed, with its sender
        (None on a stream): for a forwarder, which passes on what it cannot read, signed
        traffic included. None when nothing is waiting."""
        got = self._transport.receive()
        if got is not None:
            self.sender = got[1]
        return got

    def recv_batch(self, limit: int = 2000, readable: bool = False) -> list[Any]:
        """Every message waiting, in order (at most `limit` datagrams: periodic work must
        still run under a flood). `readable`: as for recv_datagram, the first receive."""
        batch: list[Any] = []
        for _ in range(limit):
            msgs = self.recv_datagram(readable)
            if msgs is None:
                break
            readable = False
            batch.extend(msgs)
        return batch

    def recv_msg(self) -> Any | None:
        """The next valid message, or None when nothing valid is waiting."""
        while not self._pending:
            msgs = self.recv_datagram()
            if msgs is None:
                return None
            self._pending.extend(m for m in msgs if reason_of(m) is None)
        return self._pending.popleft()

    def recv_match(self, type: str | list[str] | None = None, blocking: bool = False,
                   timeout: float | None = None) -> Any | None:
        """The next message of `type` (pymavlink's recv_match, as far as it is used here)."""
        types = [type] if isinstance(type, str) else type
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            msg = self.recv_msg()
            if msg is not None:
                if types is None or msg.get_type() in types:
                    return msg
                continue
            if not blocking:
                return None
            left = 0.1 if deadline is None else deadline - time.monotonic()
            if left <= 0:
                return None
            self.wait(min(left, 0.1))

    def wait(self, timeout: float) -> bool:
        """Block up to `timeout` s for input; True when some may be waiting."""
        if self._pending:
            return True
        try:
            return bool(select.select([self.fd], [], [], max(timeout, 0.0))[0])
        except (OSError, ValueError):
            time.sleep(max(timeout, 0.0))
            return False

    def _parse_datagram(self, data: bytes) -> list[Any]:
        """A datagram's messages: its leftover bytes never prefix the next datagram (frames
        do not span datagrams, and a junk tail must not swallow a good frame)."""
        if self.hot_attitude:
            msg = decode_attitude(data)
            if msg is not None and self._unsigned_allowed():
                return [msg]
        parser = self.mav
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # a parser error is garbage, like a bad CRC
            msgs = [mavlink2.MAVLink_bad_data(bytearray(data[:16]), PARSE_ERROR_REASON)]
        if parser.buf_len():
            msgs.append(mavlink2.MAVLink_bad_data(bytearray(b""), TRUNCATED_REASON))
            reset_parser(self.mav)
        elif parser.have_prefix_error:
            reset_parser(self.mav)
        return msgs

    def _parse_stream(self, data: bytes) -> list[Any]:
        """A byte stream's messages: a frame may span reads (the parser keeps the rest)."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:
            self.inputs.datagram([None])  # a parser exception: malformed
            reset_parser(self.mav)
            return []
        for m in msgs:
            self.inputs.message(m)
        return msgs

    def _unsigned_allowed(self) -> bool:
        """What pymavlink decides for an unsigned frame on this link."""
        signing = self.mav.signing
        if signing.secret_key is None:
            return True
        allow = signing.allow_unsigned_callback
        return allow is not None and bool(allow(self.mav, mavlink2.MAVLINK_MSG_ID_ATTITUDE))

    # --- transport ------------------------------------------------------------------------
    @property
    def transport(self) -> Any:
        """What moves the bytes: a UDP socket or a reopening byte stream (below)."""
        return self._transport

    def replace_transport(self, transport: Any) -> None:
        """Move the bytes with `transport` from now on (an in-memory one for fuzzing): it
        has `datagrams`, `connected`, `fd`, receive(), write(), send_to(), learn(), close()
        (and receive_readable(), if the link is to be drained with `readable`)."""
        self._transport.close()
        self._transport = transport
        self.fd = transport.fd

    # --- signing and lifecycle ------------------------------------------------------------
    setup_signing = mavutil.mavfile.setup_signing  # it only touches self.mav

    def close(self) -> None:
        self._transport.close()

    def __enter__(self) -> Endpoint:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Endpoint({self.label})"


# --- transports ---------------------------------------------------------------------------
class _Udp:
    """A UDP socket. udpin learns peers from valid input; udpout sends to one address."""

    datagrams = True
    connected = True

    def __init__(self, url: Url, label: str, peer_timeout_s: float) -> None:
        self.label = label
        self.last_error = ""
        self.peer_timeout_s = peer_timeout_s
        self.listening = url.scheme == "udpin"
        self.peers: dict[tuple[str, int], float] = {}  # peer -> last heard (monotonic)
        try:
            infos = socket.getaddrinfo(url.host, url.port, socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as exc:
            raise LinkError(label, f"cannot resolve {url.host}", exc) from None
        address = infos[0][4]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.listening:  # no SO_REUSEADDR: a taken port must be an error, not shared
                self.sock.bind(address)
            else:
                self.sock.bind(("127.0.0.1" if address[0].startswith("127.") else "", 0))
                self.peers[address] = float("inf")  # never forgotten
        except OSError as exc:
            self.sock.close()
            raise LinkError(label, "cannot listen" if self.listening
                            else "cannot open a udp socket", exc) from None
        self.sock.setblocking(False)
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
        self.fd = self.sock.fileno()
        self._poll = select.poll()
        self._poll.register(self.fd, select.POLLIN)

    def receive(self) -> tuple[bytes, tuple[str, int]] | None:
        while self._poll.poll(0):
            got = self._recvfrom()
            if got is not self._RETRY:
                return got  # type: ignore[return-value]
        return None

    def receive_readable(self) -> tuple[bytes, tuple[str, int]] | None:
        """receive() when poll or select has just said the socket is readable: one system
        call fewer per wake-up (a readiness that turned out spurious gives None)."""
        got = self._recvfrom()
        return self.receive() if got is self._RETRY else got  # type: ignore[return-value]

    _RETRY = object()  # an ICMP error was read instead of a datagram: look again

    def _recvfrom(self) -> tuple[bytes, tuple[str, int]] | object | None:
        try:
            return self.sock.recvfrom(65535)
        except OSError as exc:
            # A dead peer's ICMP error surfaces here once: the next datagram may wait.
            if exc.errno in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                return self._RETRY
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
                return None
            raise LinkError(self.label, "receive failed", exc) from None

    def how(self) -> str:
        host, port = self.sock.getsockname()[:2]
        if self.listening:
            return f"listening on udp {host}:{port}"
        return "sending to " + ", ".join(f"{a[0]}:{a[1]}" for a in self.peers) + \
            f" from udp {host}:{port}"

    def learn(self, addr: tuple[str, int]) -> bool:
        """A valid message came from `addr`: a listening link sends to it from now on."""
        if not self.listening:
            return False
        new = addr not in self.peers
        self.peers[addr] = time.monotonic()
        return new

    def write(self, buf: bytes) -> bool:
        """To every live peer independently (a dead peer's ICMP error must not stop the
        others); a udpin peer silent for peer_timeout_s is dropped, keeping at least one."""
        peers = self.peers
        if len(peers) == 1:  # the usual case (udpout, or one udpin peer): never dropped
            for addr in peers:
                return self.send_to(buf, addr)
        ok = True
        now = time.monotonic()
        for addr, heard in list(peers.items()):
            if len(self.peers) > 1 and heard + self.peer_timeout_s < now:
                del self.peers[addr]
                continue
            ok = self.send_to(buf, addr) and ok
        return ok

    def send_to(self, buf: bytes, addr: tuple[str, int]) -> bool:
        for _ in range(2):  # a pending ICMP error from an earlier send costs one retry
            try:
                self.sock.sendto(buf, addr)
                return True
            except BlockingIOError:
                self.last_error = f"to {addr[0]}:{addr[1]}: socket buffer full"
                return False
            except OSError as exc:
                self.last_error = f"to {addr[0]}:{addr[1]}: {_reason(exc)}"
        return False

    def close(self) -> None:
        self.sock.close()


class _Stream:
    """A byte stream (serial device, TCP) that reopens itself with back-off when it fails.

    `fd` is a fixed number: a dup of the open device or socket, or a placeholder pipe that
    never becomes readable while the link is down.
    """

    datagrams = False

    def __init__(self, url: Url, baud: int, label: str) -> None:
        self.url = url
        self.baud = url.baud or baud
        self.label = label
        self.last_error = ""
        self._handle: Any = None  # the pyserial port or socket
        self._raw = -1  # its file descriptor
        self._listener: socket.socket | None = None
        self._placeholder_r, self._placeholder_w = os.pipe()
        self.fd = os.dup(self._placeholder_r)
        self._poll = select.poll()
        self._poll.register(self.fd, select.POLLIN)
        self._retry_at = 0.0
        self._backoff = REOPEN_FIRST_S
        self._failures = 0
        if url.scheme == "tcpin":
            self._listen()
        self._open(initial=True)

    @property
    def connected(self) -> bool:
        return self._handle is not None

    def _listen(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.url.host, self.url.port))
            s.listen(1)
        except OSError as exc:
            s.close()
            raise LinkError(self.label, "cannot listen", exc) from None
        s.setblocking(False)
        self._listener = s
        os.dup2(s.fileno(), self.fd)  # readable when a peer connects

    def _connect(self) -> Any:
        """The open device or socket (raises OSError or pyserial's SerialException)."""
        if self.url.scheme == "serial":
            import serial  # pyserial: a run-time dependency, imported by serial links only

            port = serial.Serial(self.url.address, self.baud, timeout=0, write_timeout=0,
                                 exclusive=True)
            os.set_blocking(port.fileno(), False)
            return port
        if self.url.scheme == "tcpin":
            assert self._listener is not None
            conn, _ = self._listener.accept()  # BlockingIOError while nobody connects
        else:
            conn = socket.create_connection((self.url.host, self.url.port),
                                            timeout=TCP_CONNECT_TIMEOUT_S)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        return conn

    def _open(self, initial: bool = False) -> None:
        try:
            handle = self._connect()
        except BlockingIOError:
            return  # tcpin: no peer yet
        except ImportError as exc:
            raise LinkError(self.label, "serial links need pyserial (pip install pyserial)",
                            exc) from None
        except Exception as exc:  # OSError, or pyserial's SerialException
            self._failed(exc, opening=True)
            return
        self._handle = handle
        self._raw = handle.fileno()
        os.dup2(self._raw, self.fd)
        if not initial:
            log.warning("%s: open again", self.label)
        self._failures = 0
        self._backoff = REOPEN_FIRST_S

    def _failed(self, exc: BaseException, opening: bool = False) -> None:
        """Close what failed and schedule a reopen; logged at each new back-off step."""
        self._drop()
        self._failures += 1
        if not opening or self._backoff < REOPEN_MAX_S or self._failures % 30 == 0:
            log.warning("%s: %s (%s); trying again in %.1f s", self.label,
                        "cannot open" if opening else "lost", _reason(exc), self._backoff)
        self._retry_at = time.monotonic() + self._backoff
        self._backoff = min(self._backoff * 2.0, REOPEN_MAX_S)

    def _drop(self) -> None:
        if self._handle is not None:
            os.dup2(self._listener.fileno() if self._listener is not None
                    else self._placeholder_r, self.fd)
            with contextlib.suppress(Exception):
                self._handle.close()
        self._handle = None
        self._raw = -1

    def receive(self) -> tuple[bytes, None] | None:
        if self._handle is None:
            if self.url.scheme == "tcpin":
                if self._poll.poll(0):  # fd is the listener now: a peer is connecting
                    self._open()
            elif time.monotonic() >= self._retry_at:
                self._open()
            if self._handle is None:
                return None
        if not self._poll.poll(0):
            return None
        try:
            data = os.read(self._raw, STREAM_READ)
        except BlockingIOError:
            return None
        except OSError as exc:  # EIO: the device is gone (a pty whose other side closed)
            self._failed(exc)
            return None
        if not data:  # end of file: the peer closed
            self._failed(ConnectionResetError(errno.ECONNRESET, "closed by the peer"))
            return None
        return data, None

    def write(self, buf: bytes) -> bool:
        if self._handle is None:
            self.last_error = "not open (being reopened)"
            return False
        try:
            if os.write(self._raw, buf) == len(buf):
                return True
            self.last_error = "partial write (output buffer full)"
        except BlockingIOError:
            self.last_error = "output buffer full"  # dropped rather than block the loop
        except OSError as exc:
            self.last_error = _reason(exc)
            self._failed(exc)
        return False

    def how(self) -> str:
        if self.url.scheme == "serial":
            return f"{self.baud} baud"
        return "connected" if self.url.scheme == "tcp" else "accepted a peer"

    def learn(self, addr: tuple[str, int]) -> bool:
        return False

    def send_to(self, buf: bytes, addr: tuple[str, int]) -> bool:
        return self.write(buf)

    def close(self) -> None:
        self._drop()
        if self._listener is not None:
            self._listener.close()
        for fd in (self.fd, self._placeholder_r, self._placeholder_w):
            with contextlib.suppress(OSError):
                os.close(fd)


def _reason(exc: BaseException) -> str:
    """The operating system's words (pyserial wraps them in a longer message of its own)."""
    inner = exc.__cause__ or exc.__context__
    if isinstance(inner, OSError) and inner.strerror:
        return inner.strerror
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return str(exc) or type(exc).__name__


def _open_transport(url: Url, baud: int, label: str, peer_timeout_s: float) -> Any:
    if url.scheme in ("udpin", "udpout"):
        return _Udp(url, label, peer_timeout_s)
    return _Stream(url, baud, label)
