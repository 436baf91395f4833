"""The companion's end of the job transfer (the I/O around job_transfer.JobReceiver):

    MISSION_COUNT / MISSION_ITEM_INT / MISSION_CLEAR_ALL from the ground station's link
      -> JobReceiver -> job_transfer.decode -> InspectionLoop.load_job
      -> MISSION_REQUEST_INT, and MISSION_ACK with a STATUSTEXT naming any refusal

Only messages addressed to the companion's component on the command link, and only from
the ground station the command gate admits (sysid, signing), are taken (docs/jobs.md).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from ..events import Decision, Guard, refusal_text
from ..inspection_loop import InspectionLoop
from ..job_transfer import (
    JobReceiver,
    JobTransferError,
    MissionItem,
    Outgoing,
    Received,
    RequestItem,
    SendAck,
    decode,
)
from ..protocol import (
    MAV_MISSION_TYPE_MISSION,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_WARNING,
    MissionResult,
)
from ..schema import ConfigError
from .command_gate import CommandGate, addressed_to_us

log = logging.getLogger("bimppi.link")

LOAD_NAME = "JOB_LOAD"  # how refusals of a transfer are named ("JOB_LOAD refused: ...")
CLEAR_NAME = "JOB_CLEAR"
MISSION_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_CLEAR_ALL")

def mission_result(decision: Decision) -> MissionResult:
    """The MISSION_ACK for the loop's answer: DENIED while it cannot take a job now (a job
    or plan runs), INVALID when the job itself is refused."""
    if decision.accepted:
        return MissionResult.ACCEPTED
    if decision.result == MAV_RESULT_TEMPORARILY_REJECTED or \
            decision.guard in (Guard.BUSY, Guard.PLAN, Guard.JOB):
        return MissionResult.DENIED
    return MissionResult.INVALID


def item_of(msg: Any) -> MissionItem:
    return MissionItem(int(msg.command), float(msg.param1), float(msg.param2),
                       float(msg.param3), float(msg.param4), float(msg.z), int(msg.frame))


class JobLink:
    """Feed it every message of the command link (`handle`) and call `poll` regularly.
    `text(severity, text, conn)` sends a STATUSTEXT (the node's rate-limited one)."""

    def __init__(self, loop: InspectionLoop, gate: CommandGate,
                 text: Callable[[int, str, Any], None],
                 receiver: JobReceiver | None = None) -> None:
        self.loop = loop
        self.gate = gate
        self.text = text
        self.receiver = receiver or JobReceiver()
        self._peer: tuple[Any, int, int] | None = None  # (conn, sysid, compid) uploading

    def handle(self, msg: Any, conn: Any, sysid: int | None, now: float) -> bool:
        """True when `msg` was a job-transfer message for this companion (taken here)."""
        mtype = msg.get_type()
        if mtype not in MISSION_MESSAGES or not addressed_to_us(msg, sysid):
            return False
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        mission_type = int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) or 0)
        refusal = self.gate.refusal(msg, conn, src)
        if refusal is not None:
            if mtype != "MISSION_ITEM_INT":  # answer a start, not each item of a stranger
                name = CLEAR_NAME if mtype == "MISSION_CLEAR_ALL" else LOAD_NAME
                self.text(MAV_SEVERITY_WARNING, f"{name} refused: {refusal}", conn)
                conn.mav.mission_ack_send(src, comp, MissionResult.DENIED, mission_type)
            return True
        if mtype == "MISSION_CLEAR_ALL":
            if self.receiver.on_clear_all(mission_type):
                self._clear(conn, src, comp, mission_type)
            else:
                conn.mav.mission_ack_send(src, comp, MissionResult.UNSUPPORTED, mission_type)
            return True
        if mtype == "MISSION_COUNT":
            self._peer = (conn, src, comp)
            out = self.receiver.on_count(int(msg.count), mission_type, now)
        else:
            if self._peer is not None and (src, comp) != self._peer[1:]:
                return True  # another station's items are not this transfer's
            out = self.receiver.on_item(int(msg.seq), item_of(msg), mission_type, now)
        self._send(out, conn, src, comp)
        return True

    def poll(self, now: float) -> None:
        out = self.receiver.poll(now)
        if out and self._peer is not None:
            conn, src, comp = self._peer
            self._send(out, conn, src, comp)

    def _clear(self, conn: Any, src: int, comp: int, mission_type: int) -> None:
        decision: Decision = self.loop.clear_job()  # type: ignore[attr-defined]
        if not decision.accepted:
            self.text(MAV_SEVERITY_WARNING, refusal_text(CLEAR_NAME, decision), conn)
        else:
            log.info("job cleared by the ground station")
        conn.mav.mission_ack_send(src, comp, MissionResult.ACCEPTED if decision.accepted
                                  else MissionResult.DENIED, mission_type)

    def _send(self, out: list[Outgoing | Received], conn: Any, src: int, comp: int) -> None:
        for o in out:
            if isinstance(o, Received):
                self._send(self.receiver.answer(self._load(o.items, conn)), conn, src, comp)
            elif isinstance(o, RequestItem):
                conn.mav.mission_request_int_send(src, comp, o.seq, MAV_MISSION_TYPE_MISSION)
            elif isinstance(o, SendAck):
                conn.mav.mission_ack_send(src, comp, o.result, o.mission_type)

    def _load(self, items: tuple[MissionItem, ...], conn: Any) -> MissionResult:
        """The received items as a job, to the loop; its answer as the MISSION_ACK, with
        the reason of a refusal said first (the station reads it with the ACK)."""
        try:
            job = decode(items)
        except (JobTransferError, ConfigError) as exc:
            self.text(MAV_SEVERITY_WARNING, f"{LOAD_NAME} refused: {exc}", conn)
            return MissionResult.INVALID
        decision: Decision = self.loop.load_job(job)  # type: ignore[attr-defined]
        if not decision.accepted:
            self.text(MAV_SEVERITY_WARNING, refusal_text(LOAD_NAME, decision), conn)
            return mission_result(decision)
        log.info("job loaded (%d items%s)", len(items), f": {job.name}" if job.name else "")
        return MissionResult.ACCEPTED
