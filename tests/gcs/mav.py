"""Build real MAVLink 2 messages (packed and decoded, so their headers are set)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


def message(sysid: int, compid: int, name: str, *fields: Any) -> Any:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    buf = getattr(mav, f"{name}_encode")(*fields).pack(mav)
    return mavlink2.MAVLink(None).decode(bytearray(buf))
