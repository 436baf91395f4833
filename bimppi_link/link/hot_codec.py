"""The hot messages without pymavlink's generic machinery: ATTITUDE decoded and
SET_ACTUATOR_CONTROL_TARGET (the frame) encoded for the companion, ATTITUDE encoded for the
SITL vehicle, with precompiled structures.

Everything else on the wire stays with pymavlink. The layouts, ids and CRC_EXTRA bytes are
read from pymavlink's own message classes (one place for each fact), and the output is
bit-identical to pymavlink's: the same MAVLink 2 header, trailing-zero truncation, CRC,
sequence number (shared with the link's pymavlink encoder) and signature when the link
signs (tests/link/test_hot_codec.py proves it over random values).

The CRC is MAVLink's X.25 (CRC-16/MCRF4XX: polynomial 0x1021 reflected, initial 0xFFFF),
computed by fastcrc, the C library pymavlink itself uses, in one call. Without it (a
pymavlink older than its dependency on fastcrc) binascii.crc_hqx does: it computes the same
polynomial unreflected in C, and reflecting every input byte and the result turns one into
the other, two table look-ups instead of a Python loop over the frame.
"""

from __future__ import annotations

import binascii
import hashlib
import os
import struct
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as _dialect

_FRAME = _dialect.MAVLink_set_actuator_control_target_message
_ATTITUDE = _dialect.MAVLink_attitude_message
STX_V2 = 0xFD  # MAVLink 2's start byte
IFLAG_SIGNED = _dialect.MAVLINK_IFLAG_SIGNED
HEADER_LEN = 10  # STX, len, incompat, compat, seq, sysid, compid, msgid (3)
SIGNATURE_LEN = 13

_REFLECT8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_STAMP = struct.Struct("<BQ")


def x25_crc_by_hqx(data: bytes | bytearray | memoryview) -> int:
    """MAVLink's CRC of `data` (what pymavlink's x25crc(data).crc gives), by crc_hqx."""
    c = binascii.crc_hqx(bytes(data).translate(_REFLECT8), 0xFFFF)
    return _REFLECT8[c >> 8] | (_REFLECT8[c & 0xFF] << 8)


try:
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:
    _mcrf4xx = None

# MAVLink's CRC of a bytes-like object: fastcrc's when installed (a third of crc_hqx's time
# with its reflections, for the two CRCs of every sample), else x25_crc_by_hqx.
x25_crc: Callable[[bytes | bytearray | memoryview], int] = _mcrf4xx or x25_crc_by_hqx


class MessageEncoder:
    """One message type for one link, sharing the link's pymavlink encoder's state.

    `mav` is the link's pymavlink MAVLink object: its seq, srcSystem, srcComponent and
    signing are read at every call (a learned sysid or a key set later take effect), and
    seq and the signing timestamp advance as pymavlink's send would advance them.
    `encode` takes the message's fields in wire order (pymavlink's `ordered_fieldnames`,
    arrays flattened), as its `unpacker` packs them.
    """

    __slots__ = ("_crc_extra", "_id_high", "_id_low", "_mav", "_pack")

    def __init__(self, mav: Any, message: type) -> None:
        self._mav = mav
        self._pack = message.unpacker.pack  # type: ignore[attr-defined]
        self._id_low, self._id_high = message.id & 0xFFFF, message.id >> 16  # type: ignore[attr-defined]
        self._crc_extra = message.crc_extra  # type: ignore[attr-defined]

    def encode(self, *wire_fields: Any) -> bytes:
        """The message's bytes, as `mav.send(mav.<message>_encode(...))` would write them;
        advances `mav.seq` (and the signing timestamp) by one."""
        mav = self._mav
        payload = self._pack(*wire_fields)
        # MAVLink 2 drops trailing zero bytes (at least one byte stays)
        payload = payload.rstrip(b"\0") or payload[:1]
        signing = mav.signing
        signed = signing.sign_outgoing
        buf = bytearray(_HEADER.pack(STX_V2, len(payload), IFLAG_SIGNED if signed else 0, 0,
                                     mav.seq, mav.srcSystem, mav.srcComponent,
                                     self._id_low, self._id_high))
        buf += payload
        buf.append(self._crc_extra)
        crc = x25_crc(memoryview(buf)[1:])
        del buf[-1]
        buf += _CRC.pack(crc)
        if signed:
            buf += _STAMP.pack(signing.link_id, signing.timestamp)[:7]
            buf += hashlib.sha256(signing.secret_key + buf).digest()[:6]
            signing.timestamp += 1
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return bytes(buf)


class FrameEncoder:
    """SET_ACTUATOR_CONTROL_TARGET (the companion's frame) for one link (MessageEncoder)."""

    __slots__ = ("_encode",)

    MSG_ID = _FRAME.id

    def __init__(self, mav: Any) -> None:
        self._encode = MessageEncoder(mav, _FRAME).encode

    def encode(self, time_usec: int, group_mlx: int, target_system: int,
               target_component: int, controls: list[float] | tuple[float, ...]) -> bytes:
        """The frame's bytes, as `mav.set_actuator_control_target_encode(...)` packed by
        `mav` would be; advances `mav.seq` (and the signing timestamp) by one."""
        return self._encode(time_usec, *controls, group_mlx, target_system, target_component)


def attitude_encoder(mav: Any) -> MessageEncoder:
    """ATTITUDE for one link (what the SITL vehicle sends most): `encode(time_boot_ms, roll,
    pitch, yaw, rollspeed, pitchspeed, yawspeed)`, ATTITUDE's wire order being its declared
    order."""
    return MessageEncoder(mav, _ATTITUDE)


class Attitude:
    """A decoded ATTITUDE with the parts of pymavlink's message the companion reads."""

    __slots__ = ("_buf", "_comp", "_seq", "_src", "pitch", "pitchspeed", "roll", "rollspeed",
                 "time_boot_ms", "yaw", "yawspeed")

    _signed = False  # the hot path takes unsigned frames only

    def __init__(self, buf: bytes, seq: int, src: int, comp: int,
                 fields: tuple[Any, ...]) -> None:
        self._buf, self._seq, self._src, self._comp = buf, seq, src, comp
        (self.time_boot_ms, self.roll, self.pitch, self.yaw, self.rollspeed, self.pitchspeed,
         self.yawspeed) = fields

    def get_type(self) -> str:
        return "ATTITUDE"

    def get_msgId(self) -> int:  # noqa: N802  (pymavlink's name)
        return _ATTITUDE.id

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._comp

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytes:
        return self._buf


_ATT_LEN = _ATTITUDE.unpacker.size
_ATT_UNPACK = _ATTITUDE.unpacker.unpack
_ATT_ID = _ATTITUDE.id
_ATT_CRC_EXTRA = bytes([_ATTITUDE.crc_extra])
_ZEROS = bytes(_ATT_LEN)


def decode_attitude(data: bytes) -> Attitude | None:
    """`data` as one ATTITUDE when it is exactly one unsigned MAVLink 2 ATTITUDE frame with
    a good CRC; None for anything else (the caller gives it to pymavlink, which also
    accounts for what is wrong with it)."""
    n = len(data)
    if n < HEADER_LEN + 3 or data[0] != STX_V2 or data[2] != 0:  # data[2]: incompat flags
        return None
    plen = data[1]
    if n != HEADER_LEN + plen + 2 or plen > _ATT_LEN or plen == 0 \
            or data[7] | (data[8] << 8) | (data[9] << 16) != _ATT_ID:
        return None
    end = HEADER_LEN + plen
    if x25_crc(data[1:end] + _ATT_CRC_EXTRA) != data[end] | (data[end + 1] << 8):
        return None
    payload = data[HEADER_LEN:end]
    if plen < _ATT_LEN:
        payload += _ZEROS[plen:]
    return Attitude(data, data[4], data[5], data[6], _ATT_UNPACK(payload))
