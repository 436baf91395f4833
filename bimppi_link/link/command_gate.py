"""Who may command the companion: addressing, the ground station's sysid, signing.

The gate only decides; the node acks and says why. A command that passes it goes to the
inspection loop, which applies the mode machine's guards (docs/companion.md).
"""

from __future__ import annotations

from typing import Any

from ..protocol import (
    COMPANION_COMPID,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_ESTIMATE_RESET,
    MAV_CMD_JOB_CONTROL,
    MAV_CMD_JOB_START,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_GOTO,
    MAV_CMD_PLAN_START,
)
from . import mav, signing

COMMAND_NAMES = {MAV_CMD_DO_SET_MODE: "SET_MODE", MAV_CMD_PLAN_START: "PLAN_START",
                 MAV_CMD_PLAN_ABORT: "PLAN_ABORT", MAV_CMD_PLAN_GOTO: "PLAN_GOTO",
                 MAV_CMD_JOB_START: "JOB_START", MAV_CMD_JOB_CONTROL: "JOB_CONTROL",
                 MAV_CMD_ESTIMATE_RESET: "ESTIMATE_RESET"}


def command_name(command: int) -> str:
    return COMMAND_NAMES.get(command, f"command {command}")


def addressed_to_us(msg: Any, sysid: int | None) -> bool:
    """A COMMAND_LONG for (sysid, COMPANION_COMPID); others are not ours to answer."""
    return sysid is not None and msg.target_system == sysid \
        and msg.target_component == COMPANION_COMPID


class CommandGate:
    """Commands are obeyed from `gcs_sysid` only and, with a signer, only signed and only
    on the signed link (`command_link`)."""

    def __init__(self, gcs_sysid: int, command_link: Any,
                 signer: signing.SignatureChecker | None) -> None:
        self.gcs_sysid = gcs_sysid
        self.command_link = command_link
        self.signer = signer

    def refusal(self, msg: Any, conn: Any, src: int) -> str | None:
        """Why the command `msg` that arrived on `conn` from `src` is refused, or None."""
        signer = self.signer
        if signer is not None:
            if conn is not self.command_link:
                return "signing: commands are accepted only on the signed GCS link"
            if not getattr(msg, "_signed", False):
                return (f"signing: {signer.reason(msg)}" if mav.is_signed_flag(msg)
                        else "signing: unsigned command (signing is required)")
        if src != self.gcs_sysid:
            return f"sysid: {src} is not the GCS ({self.gcs_sysid})"
        return None
