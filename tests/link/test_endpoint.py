"""The one MAVLink endpoint over real sockets and a pseudo-terminal pair: URLs, errors that
name the link, one receive per datagram, peers, byte streams, serial reconnect."""

from __future__ import annotations

import errno
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from tty import setraw
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link.link.endpoint import Endpoint, LinkError, parse_url
from bimppi_link.link.hot_codec import Attitude
from bimppi_link.processes import free_udp_port

from .fakes import wait_for


class Sink:
    def __init__(self) -> None:
        self.buf = b""

    def write(self, buf: bytes) -> None:
        self.buf = buf


def frame(build: Callable[[Any], Any], sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink2.MAVLink(Sink(), sysid, compid)
    mav.send(build(mav))
    return mav.file.buf


def heartbeat(sysid: int = 1) -> bytes:
    return frame(lambda m: m.heartbeat_encode(2, 3, 0, 0, 0), sysid)


def attitude(boot_ms: int = 1000) -> bytes:
    return frame(lambda m: m.attitude_encode(boot_ms, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6))


def udp_peer() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(5.0)
    return s


def test_one_url_parser_with_one_default_host() -> None:
    assert str(parse_url("udp::14550")) == "udpin:0.0.0.0:14550"
    assert str(parse_url("udpin::14550")) == "udpin:0.0.0.0:14550"
    assert str(parse_url("/dev/ttyAMA0")) == "serial:/dev/ttyAMA0"
    assert parse_url("serial:/dev/ttyAMA0:921600").baud == 921600
    assert parse_url("tcp:127.0.0.1:5760").speaks_first


@pytest.mark.parametrize(("url", "what"), [
    ("udpout::14550", "needs a host"), ("ftp:x:1", "scheme must be"),
    ("serial:", "no serial device"), ("udp:h:0", "port in 1..65535")])
def test_a_bad_url_names_the_link_and_what_is_wrong(url: str, what: str) -> None:
    with pytest.raises(LinkError) as exc:
        Endpoint(url, sysid=1, compid=191, name="autopilot")
    assert str(exc.value).startswith("autopilot link: ") and what in str(exc.value)


def test_a_busy_port_names_the_link_and_its_port() -> None:
    taken = udp_peer()
    port = taken.getsockname()[1]
    try:
        with pytest.raises(LinkError) as exc:
            Endpoint(f"udpin:127.0.0.1:{port}", sysid=1, compid=191, name="autopilot")
        assert str(exc.value) == (f"autopilot link udpin:127.0.0.1:{port}: cannot listen: "
                                  "address already in use")
        assert exc.value.errno == errno.EADDRINUSE and isinstance(exc.value, OSError)
    finally:
        taken.close()


class CountingSocket:
    """The endpoint's socket, counting receive calls and the ones that failed."""

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self.calls = 0
        self.failed = 0

    def recvfrom(self, n: int) -> tuple[bytes, Any]:
        self.calls += 1
        try:
            return self._sock.recvfrom(n)
        except OSError:
            self.failed += 1
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


def test_draining_costs_one_receive_per_datagram_and_none_that_fails() -> None:
    ep = Endpoint(f"udpin:127.0.0.1:{free_udp_port()}", sysid=1, compid=191)
    peer = udp_peer()
    counting = CountingSocket(ep.sock)
    ep._transport.sock = counting  # the real socket underneath
    try:
        address = ep.sock.getsockname()
        for i in range(5):
            peer.sendto(attitude(1000 + i), address)
        end = time.monotonic() + 5
        while ep.inputs.datagrams < 5 and time.monotonic() < end:
            ep.wait(1.0)
            ep.recv_batch()
        assert (counting.calls, counting.failed) == (5, 0)
        assert ep.recv_batch() == [] and ep.recv_datagram() is None
        assert (counting.calls, counting.failed) == (5, 0)  # nothing waiting: no receive
    finally:
        ep.close()
        peer.close()


class CountingPoll:
    """The UDP transport's poll object, counting its calls."""

    def __init__(self, poll: Any) -> None:
        self._poll = poll
        self.calls = 0

    def poll(self, timeout: float) -> list[Any]:
        self.calls += 1
        return list(self._poll.poll(timeout))


def test_a_link_known_readable_skips_the_first_poll() -> None:
    """After the caller's select said readable, the first datagram is received at once:
    two datagrams cost two receives and two polls (is there another? is there a third?),
    not three; a readiness with nothing behind it gives nothing and no error."""
    ep = Endpoint(f"udpin:127.0.0.1:{free_udp_port()}", sysid=1, compid=191)
    peer = udp_peer()
    counting = CountingSocket(ep.sock)
    ep._transport.sock = counting
    polls = CountingPoll(ep._transport._poll)
    ep._transport._poll = polls
    try:
        for i in range(2):
            peer.sendto(attitude(1000 + i), ep.sock.getsockname())
        wait_for(lambda: polls._poll.poll(0))  # both sent; the first at least arrived
        time.sleep(0.05)
        got = ep.recv_batch(readable=True)
        assert [m.time_boot_ms for m in got] == [1000, 1001]
        assert (counting.calls, counting.failed, polls.calls) == (2, 0, 2)
        assert ep.recv_batch(readable=True) == []  # a spurious readiness
        assert (counting.calls, counting.failed) == (3, 1)
    finally:
        ep.close()
        peer.close()


def test_a_batch_keeps_order_and_each_datagram_stands_alone() -> None:
    ep = Endpoint(f"udpin:127.0.0.1:{free_udp_port()}", sysid=1, compid=191)
    peer = udp_peer()
    try:
        address = ep.sock.getsockname()
        good = attitude(7)
        peer.sendto(good[:-3], address)  # cut short: must not swallow the next datagram
        peer.sendto(good, address)
        peer.sendto(heartbeat() + heartbeat(), address)
        got: list[Any] = []
        while ep.inputs.datagrams < 3:
            ep.wait(1.0)
            got += ep.recv_batch()
        assert [m.get_type() for m in got] == ["BAD_DATA", "ATTITUDE", "HEARTBEAT", "HEARTBEAT"]
        assert ep.inputs.dropped["truncated"] == 1 and ep.inputs.decoded == 2  # datagrams
    finally:
        ep.close()
        peer.close()


def test_udpin_sends_to_every_peer_that_sent_a_valid_message_only() -> None:
    ep = Endpoint(f"udpin:127.0.0.1:{free_udp_port()}", sysid=1, compid=191)
    good, junk = udp_peer(), udp_peer()
    try:
        address = ep.sock.getsockname()
        junk.sendto(b"\xfd junk", address)
        good.sendto(heartbeat(), address)
        while ep.inputs.datagrams < 2:
            ep.wait(1.0)
            ep.recv_batch()
        assert ep.peers == [good.getsockname()]
        ep.mav.heartbeat_send(18, 8, 0, 0, 0)
        data, _ = good.recvfrom(65535)
        assert mavlink2.MAVLink(Sink()).parse_buffer(data)[0].get_type() == "HEARTBEAT"
    finally:
        for c in (ep, good, junk):
            c.close()


def test_hot_attitude_decoding_and_its_pymavlink_fallback() -> None:
    ep = Endpoint(f"udpin:127.0.0.1:{free_udp_port()}", sysid=1, compid=191, hot_attitude=True)
    peer = udp_peer()
    try:
        peer.sendto(attitude(42), ep.sock.getsockname())
        ep.wait(5.0)
        (msg,) = ep.recv_batch()
        assert isinstance(msg, Attitude) and msg.time_boot_ms == 42
        # a link that demands signatures refuses the unsigned frame, as pymavlink would
        ep.setup_signing(bytes(32), sign_outgoing=True, allow_unsigned_callback=None)
        peer.sendto(attitude(43), ep.sock.getsockname())
        ep.wait(5.0)
        (msg,) = ep.recv_batch()
        assert msg.get_type() == "BAD_DATA"
    finally:
        ep.close()
        peer.close()


def test_a_tcp_stream_reassembles_frames_across_reads_and_reconnects() -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(5.0)
    port = server.getsockname()[1]
    ep = Endpoint(f"tcp:127.0.0.1:{port}", sysid=1, compid=191, name="autopilot")
    fd = ep.fd
    try:
        peer, _ = server.accept()
        data = heartbeat() + attitude()
        peer.sendall(data[:5])
        time.sleep(0.05)
        peer.sendall(data[5:])
        got: list[Any] = []
        end = time.monotonic() + 5
        while len(got) < 2 and time.monotonic() < end:
            ep.wait(0.1)
            got += ep.recv_batch()
        assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE"]
        peer.close()  # the autopilot's port restarts
        wait_for(lambda: ep.recv_batch() == [] and not ep.connected)
        server.setblocking(False)

        def accepted() -> socket.socket | None:
            ep.recv_batch()  # the endpoint's loop: it reconnects with back-off by itself
            try:
                return server.accept()[0]
            except BlockingIOError:
                return None
        again = wait_for(accepted)
        again.sendall(heartbeat(sysid=9))
        msg = wait_for(lambda: ep.recv_msg())
        assert msg.get_srcSystem() == 9 and ep.fd == fd  # select loops keep working
        again.close()
    finally:
        ep.close()
        server.close()


class Pty:
    """A pseudo-terminal pair whose slave is reachable through `link` (a symlink), with a
    pymavlink autopilot on the master side."""

    def __init__(self, link: Path) -> None:
        self.master, slave = os.openpty()
        setraw(slave)  # as a UART: no echo or line editing before the endpoint opens it
        self.link = link
        link.symlink_to(os.ttyname(slave))
        os.close(slave)
        self.mav = mavlink2.MAVLink(self, 1, 1)
        self.parser = mavlink2.MAVLink(Sink())
        self.parser.robust_parsing = True

    def write(self, buf: bytes) -> None:
        os.write(self.master, buf)

    def read(self) -> list[Any]:
        os.set_blocking(self.master, False)
        try:
            data = os.read(self.master, 65536)
        except (BlockingIOError, OSError):
            return []
        return [m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def unplug(self) -> None:
        os.close(self.master)
        self.link.unlink()


def test_serial_over_a_pty_both_ways(tmp_path: Path) -> None:
    tty = Pty(tmp_path / "ttyAP")
    ep = Endpoint(f"serial:{tty.link}:921600", sysid=1, compid=191, name="autopilot")
    try:
        tty.mav.heartbeat_send(2, 3, 0, 0, 0)
        msg = wait_for(lambda: ep.recv_msg())
        assert msg.get_type() == "HEARTBEAT"
        ep.mav.heartbeat_send(18, 8, 0, 0, 0)
        got = wait_for(tty.read)
        assert got[0].get_type() == "HEARTBEAT" and got[0].get_srcComponent() == 191
    finally:
        ep.close()
        tty.unplug()


def test_a_serial_device_that_disappears_and_comes_back(tmp_path: Path,
                                                         caplog: pytest.LogCaptureFixture
                                                         ) -> None:
    caplog.set_level("INFO", logger="bimppi.link")
    tty = Pty(tmp_path / "ttyAP")
    ep = Endpoint(f"serial:{tty.link}", sysid=1, compid=191, name="autopilot")
    fd = ep.fd
    try:
        tty.mav.heartbeat_send(2, 3, 0, 0, 0)
        wait_for(lambda: ep.recv_msg())
        tty.unplug()
        wait_for(lambda: ep.recv_batch() == [] and not ep.connected)
        ep.mav.heartbeat_send(18, 8, 0, 0, 0)  # sending while it is gone: counted, no raise
        assert ep.send_errors >= 1 and "send failed" not in caplog.text  # the loss says it
        time.sleep(0.3)
        assert ep.recv_batch() == []  # still gone: retried with back-off, no exception
        tty = Pty(tmp_path / "ttyAP")  # plugged in again (another pty behind the same name)
        tty.mav.heartbeat_send(2, 3, 0, 0, 0)
        wait_for(lambda: ep.recv_batch() or ep.connected, 10.0)
        tty.mav.heartbeat_send(2, 3, 0, 0, 0)
        msg = wait_for(lambda: ep.recv_msg(), 5.0)
        assert msg.get_type() == "HEARTBEAT" and ep.fd == fd  # select loops keep working
        text = caplog.text
        assert f"autopilot link serial:{tty.link}: lost" in text
        assert "cannot open (No such file or directory); trying again in" in text
        assert f"autopilot link serial:{tty.link}: open again" in text
    finally:
        ep.close()
        tty.unplug()


def test_tcpin_accepts_a_peer_and_the_next_one_after_it_leaves() -> None:
    port = free_udp_port()
    ep = Endpoint(f"tcpin:127.0.0.1:{port}", sysid=1, compid=191, name="GCS")
    try:
        for sysid in (5, 6):  # a ground station, then another after the first left
            peer = socket.create_connection(("127.0.0.1", port), timeout=5.0)
            peer.sendall(heartbeat(sysid))
            msg = wait_for(lambda: ep.recv_msg())
            assert msg.get_srcSystem() == sysid and ep.connected
            ep.mav.heartbeat_send(18, 8, 0, 0, 0)
            data = peer.recv(65535)
            assert mavlink2.MAVLink(Sink()).parse_buffer(data)[0].get_srcComponent() == 191
            peer.close()
            wait_for(lambda: ep.recv_batch() == [] and not ep.connected)
    finally:
        ep.close()


def test_a_serial_device_absent_at_start_is_waited_for(tmp_path: Path) -> None:
    link = tmp_path / "ttyLATE"
    ep = Endpoint(f"serial:{link}:57600", sysid=1, compid=191, name="autopilot")
    tty = None
    try:
        # absent: no exception, nothing received; the endpoint opens it on a later receive
        assert not ep.connected and ep.recv_batch() == []
        tty = Pty(link)
        wait_for(lambda: ep.recv_batch() == [] and ep.connected, 10.0)  # its reopen back-off
        tty.mav.heartbeat_send(2, 3, 0, 0, 0)  # sent once the device is open: it must arrive
        assert wait_for(lambda: ep.recv_msg()).get_type() == "HEARTBEAT"
    finally:
        ep.close()
        if tty is not None:
            tty.unplug()


def test_recv_raw_passes_on_any_datagram_unparsed_without_learning_its_sender() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with Endpoint(f"udpin:127.0.0.1:{port}", sysid=1, compid=1, learn_peers=True) as ep, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.bind(("127.0.0.1", 0))
        garbage = b"\xfd\x01not mavlink at all"
        sender.sendto(garbage, ep.sock.getsockname())
        got = None
        for _ in range(100):
            got = ep.recv_raw()
            if got is not None:
                break
            time.sleep(0.01)
        assert got == (garbage, sender.getsockname())
        assert ep.sender == sender.getsockname()
        assert ep.peers == [] and ep.recv_raw() is None  # a forwarder picks its own peers
