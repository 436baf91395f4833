"""The hot path's codec is bit-identical to pymavlink's encoder and decoder."""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link.link.hot_codec import (
    Attitude,
    FrameEncoder,
    MessageEncoder,
    decode_attitude,
    x25_crc,
    x25_crc_by_hqx,
)

# every float32 bit pattern (NaN and infinities too), exact zeros for MAVLink 2's trailing-zero
# cut, and values in the range frames carry
float32 = st.integers(0, 2**32 - 1).map(lambda b: struct.unpack("<f", struct.pack("<I", b))[0])
value = st.one_of(float32, st.just(0.0), st.floats(-2.0, 2.0, width=32))
byte = st.integers(0, 255)


class Sink:
    def __init__(self) -> None:
        self.buf = b""

    def write(self, buf: bytes) -> None:
        self.buf = buf


def bits(x: float) -> bytes:
    return struct.pack("<f", x)


def pair(sysid: int, compid: int, seq: int, key: bytes | None, link_id: int,
         stamp: int) -> tuple[mavlink2.MAVLink, mavlink2.MAVLink, Sink]:
    ours, theirs = (mavlink2.MAVLink(Sink(), sysid, compid) for _ in range(2))
    for mav in (ours, theirs):
        mav.seq = seq
        if key is not None:
            mav.signing.secret_key = key
            mav.signing.sign_outgoing = True
            mav.signing.link_id = link_id
            mav.signing.timestamp = stamp
    return ours, theirs, theirs.file


@settings(max_examples=300, deadline=None)
@given(usec=st.integers(0, 2**64 - 1), group=byte, target=byte, target_comp=byte,
       controls=st.lists(value, min_size=8, max_size=8), sysid=byte, compid=byte, seq=byte,
       key=st.one_of(st.none(), st.binary(min_size=32, max_size=32)), link_id=byte,
       stamp=st.integers(0, 2**48 - 2), frames=st.integers(1, 3))
def test_frame_is_pymavlinks_frame(usec, group, target, target_comp, controls, sysid, compid,
                                   seq, key, link_id, stamp, frames):
    ours, theirs, sink = pair(sysid, compid, seq, key, link_id, stamp)
    encoder = FrameEncoder(ours)
    for _ in range(frames):  # consecutive frames: seq and the signing timestamp advance
        mine = encoder.encode(usec, group, target, target_comp, controls)
        theirs.send(theirs.set_actuator_control_target_encode(usec, group, target,
                                                              target_comp, controls))
        assert mine == sink.buf
        assert ours.seq == theirs.seq
        assert ours.signing.timestamp == theirs.signing.timestamp


@settings(max_examples=300, deadline=None)
@given(boot_ms=st.integers(0, 2**32 - 1), fields=st.lists(value, min_size=6, max_size=6),
       sysid=byte, compid=byte, seq=byte,
       key=st.one_of(st.none(), st.binary(min_size=32, max_size=32)), link_id=byte,
       stamp=st.integers(0, 2**48 - 2), messages=st.integers(1, 3))
def test_encoded_attitude_is_pymavlinks_attitude(boot_ms, fields, sysid, compid, seq, key,
                                                 link_id, stamp, messages):
    """What the SITL vehicle sends: ATTITUDE's wire order is its declared order."""
    assert mavlink2.MAVLink_attitude_message.ordered_fieldnames == \
        mavlink2.MAVLink_attitude_message.fieldnames
    ours, theirs, sink = pair(sysid, compid, seq, key, link_id, stamp)
    encoder = MessageEncoder(ours, mavlink2.MAVLink_attitude_message)
    for _ in range(messages):
        mine = encoder.encode(boot_ms, *fields)
        theirs.send(theirs.attitude_encode(boot_ms, *fields))
        assert mine == sink.buf
        assert ours.seq == theirs.seq
        assert ours.signing.timestamp == theirs.signing.timestamp


@settings(max_examples=300, deadline=None)
@given(boot_ms=st.integers(0, 2**32 - 1), fields=st.lists(value, min_size=6, max_size=6),
       sysid=byte, compid=byte, seq=byte)
def test_attitude_is_pymavlinks_attitude(boot_ms, fields, sysid, compid, seq):
    sender = mavlink2.MAVLink(Sink(), sysid, compid)
    sender.seq = seq
    sender.send(sender.attitude_encode(boot_ms, *fields))
    data = sender.file.buf
    reference = mavlink2.MAVLink(Sink()).parse_buffer(data)[0]
    mine = decode_attitude(data)
    assert isinstance(mine, Attitude)
    assert mine.get_type() == reference.get_type()
    assert mine.time_boot_ms == reference.time_boot_ms
    for name in ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"):
        assert bits(getattr(mine, name)) == bits(getattr(reference, name)), name
    assert (mine.get_srcSystem(), mine.get_srcComponent(), mine.get_seq()) == \
        (reference.get_srcSystem(), reference.get_srcComponent(), reference.get_seq())
    assert mine.get_msgbuf() == bytes(reference.get_msgbuf())


@settings(max_examples=200, deadline=None)
@given(data=st.binary(min_size=0, max_size=60), boot_ms=st.integers(0, 2**32 - 1),
       flip=st.integers(0, 40 * 8 - 1))
def test_anything_but_one_good_attitude_goes_to_pymavlink(data, boot_ms, flip):
    assert decode_attitude(data) is None or decode_attitude(data).get_msgbuf() == data
    sender = mavlink2.MAVLink(Sink(), 1, 1)
    sender.send(sender.attitude_encode(boot_ms, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    good = bytearray(sender.file.buf)
    i, bit = divmod(flip % (len(good) * 8), 8)
    good[i] ^= 1 << bit
    assert decode_attitude(bytes(good)) is None  # a CRC catches every one-bit error
    sender.send(sender.heartbeat_encode(6, 8, 0, 0, 0))
    assert decode_attitude(sender.file.buf) is None  # another message


def test_signed_attitude_is_left_to_pymavlink():
    sender = mavlink2.MAVLink(Sink(), 1, 1)
    sender.signing.secret_key = bytes(32)
    sender.signing.sign_outgoing = True
    sender.send(sender.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    assert decode_attitude(sender.file.buf) is None


def mcrf4xx_by_definition(data: bytes) -> int:
    """CRC-16/MCRF4XX bit by bit: polynomial 0x1021 reflected (0x8408), initial 0xFFFF."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


def test_crc_check_value():
    # the catalogued check value of CRC-16/MCRF4XX, for "123456789"
    assert mcrf4xx_by_definition(b"123456789") == 0x6F91


@given(st.binary(max_size=300))
def test_crc_is_x25(data):
    # the one the hot path uses (fastcrc's when installed), the fallback, and pymavlink's
    crc = mcrf4xx_by_definition(data)
    assert x25_crc(data) == x25_crc_by_hqx(data) == mavlink2.x25crc(data).crc == crc
    assert x25_crc(memoryview(bytearray(b"\0" + data))[1:]) == crc  # as encode passes it
