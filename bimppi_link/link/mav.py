"""pymavlink, set up once for the whole companion: MAVLink 2, the contract's mode names,
URL parsing and opening a link with the companion's identity.

This is the one place that extends pymavlink's mode table (mavutil.mode_mapping_acm) with
the contract's REVERSE and INSPECT, from protocol.CONTRACT_MODES.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from ..protocol import CONTRACT_MODES

mavutil.set_dialect("ardupilotmega")
mavlink: Any = mavutil.mavlink


def install_mode_names() -> None:
    """Teach pymavlink the contract's modes (idempotent; mutates the shared dict in place so
    mode_mapping_byname/bynumber and mode_string_v10 all see them)."""
    for number, name in CONTRACT_MODES.items():
        mavutil.mode_mapping_acm[number] = name


install_mode_names()

SCHEMES = ("udp", "udpin", "udpout", "tcp", "tcpin", "serial")


@dataclass(frozen=True)
class Url:
    scheme: str
    address: str  # host:port, or a device path
    baud: int | None = None

    @property
    def device(self) -> str:
        """What pymavlink's mavlink_connection expects."""
        if self.scheme == "serial":
            return self.address
        scheme = "udpin" if self.scheme == "udp" else self.scheme
        return f"{scheme}:{self.address}"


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
        return Url("serial", device, int(baud) if baud else None)
    host, _, port = rest.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"MAVLink URL {url!r}: needs HOST:PORT with a port in 1..65535")
    if scheme in ("udpout", "tcp") and not host:
        raise ValueError(f"MAVLink URL {url!r}: needs a host")
    return Url(scheme, f"{host or '0.0.0.0'}:{port}")


def open_link(url: str, *, sysid: int, compid: int, baud: int = 115200) -> Any:
    """A pymavlink connection speaking MAVLink 2 as (sysid, compid)."""
    parsed = parse_url(url)
    kwargs: dict[str, Any] = {"source_system": sysid, "source_component": compid,
                              "robust_parsing": True, "dialect": "ardupilotmega"}
    if parsed.scheme == "serial":
        kwargs["baud"] = parsed.baud or baud
    if parsed.scheme == "tcp":
        kwargs["autoreconnect"] = True
    conn = mavutil.mavlink_connection(parsed.device, **kwargs)
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    return conn


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte secret: a 32-byte raw file, 64 hex digits, or a passphrase (SHA-256 of
    its text, as MAVProxy's `signing setup` does)."""
    p = Path(path)
    data = p.read_bytes()
    if len(data) == 32:
        return data
    text = data.decode("utf-8", "replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError(f"signing key file {p} is empty")
    return hashlib.sha256(text.encode("utf-8")).digest()


def is_signed_flag(msg: Any) -> bool:
    """The message carried a signature block (good or bad)."""
    header = getattr(msg, "_header", None)
    return bool(header is not None and header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)


def mode_name(custom_mode: int) -> str:
    return mavutil.mode_mapping_acm.get(custom_mode, str(custom_mode))
