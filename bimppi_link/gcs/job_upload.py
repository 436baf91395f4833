"""Uploading a job to the companion, from the ground station's side: job_transfer.JobSender
fed with what the companion answers, the reason of a refusal read from its STATUSTEXT, and
the outcome as a Verdict for the operator. The CLI's blocking loop (connection.py) and the
MAVProxy module's packet/idle callbacks both drive this same object; `send` is the one
place that puts its messages on a link."""

from __future__ import annotations

from typing import Any

from ..job import JobFile, stops
from ..job_transfer import JobSender, MissionItem, Outgoing, SendCount, SendItem, encode
from ..protocol import (
    COMPANION_COMPID,
    MAV_MISSION_TYPE_MISSION,
    MISSION_RETRIES,
    MISSION_TIMEOUT_S,
    MissionResult,
)
from .commands import ExitCode, Text, TextAssembler, Verdict, pick_reason
from .tracker import REASON_GRACE_S, ack_is_for_us

REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")  # the old form is answered too


def job_label(job: JobFile) -> str:
    name = f" {job.name!r}" if job.name else ""
    return f"job load{name} ({len(stops(job.job))} stops)"


def interpret_upload(label: str, result: MissionResult | int | None, reason: str | None,
                     error: str = "") -> Verdict:
    """The upload's end for the operator and the exit status."""
    if result is None:
        return Verdict(ExitCode.TIMEOUT, None, None, f"{label}: {error} from the companion")
    name = result.name if isinstance(result, MissionResult) else f"result {result}"
    if result == MissionResult.ACCEPTED:
        return Verdict(ExitCode.ACCEPTED, int(result), None, f"{label}: ACCEPTED")
    code = ExitCode.DENIED if result in (MissionResult.INVALID, MissionResult.DENIED) \
        else ExitCode.FAILED
    because = f": {reason}" if reason else " (no reason given)"
    return Verdict(code, int(result), reason, f"{label}: {name}{because}")


class UploadTracker:
    """One upload: `start`, then `feed` every message and `poll` regularly; send what each
    returns (`send`). `verdict` is set when it has ended."""

    def __init__(self, job: JobFile, target_sysid: int, gcs_sysid: int,
                 require_signed: bool = False, timeout_s: float = MISSION_TIMEOUT_S,
                 retries: int = MISSION_RETRIES, grace: float = REASON_GRACE_S) -> None:
        self.label = job_label(job)
        self.items: tuple[MissionItem, ...] = encode(job)
        self.sender = JobSender(self.items, timeout_s, retries)
        self.target_sysid = target_sysid
        self.gcs_sysid = gcs_sysid
        self.require_signed = require_signed  # as AckTracker: unsigned answers are forgeries
        self.grace = grace
        self.texts: list[Text] = []
        self.assembler = TextAssembler()
        self.verdict: Verdict | None = None
        self._ended_at: float | None = None

    def start(self, now: float) -> list[Outgoing]:
        return self.sender.start(now)

    def feed(self, msg: Any, now: float) -> list[Outgoing]:
        if self.verdict is not None:
            return []
        try:
            if msg.get_srcSystem() != self.target_sysid or \
                    msg.get_srcComponent() != COMPANION_COMPID:
                return []
            if self.require_signed and not getattr(msg, "_signed", False):
                return []
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                text = self.assembler.push_msg(msg)
                if text:
                    self.texts.append(Text(now, COMPANION_COMPID, int(msg.severity), text))
                self.poll(now)
                return []
            if kind not in (*REQUESTS, "MISSION_ACK") or not ack_is_for_us(msg, self.gcs_sysid) \
                    or int(getattr(msg, "mission_type", 0) or 0) != MAV_MISSION_TYPE_MISSION:
                return []
            if kind == "MISSION_ACK":
                self.sender.on_ack(int(msg.type), now)
                self.poll(now)
                return []
            return self.sender.on_request(int(msg.seq), now)
        except (AttributeError, TypeError, ValueError):
            return []  # a malformed message is no answer

    def poll(self, now: float) -> list[Outgoing]:
        if self.verdict is not None:
            return []
        out = self.sender.poll(now)
        outcome = self.sender.outcome
        if outcome is None:
            return out
        if self._ended_at is None:
            self._ended_at = now
        reason = pick_reason(self.texts, COMPANION_COMPID)
        if outcome.result is None or outcome.accepted or reason is not None \
                or now >= self._ended_at + self.grace:
            self.verdict = interpret_upload(self.label, outcome.result, reason, outcome.error)
        return out

    @property
    def wake_at(self) -> float:
        """When `poll` next has something to do (for a blocking loop's wait)."""
        if self._ended_at is not None:
            return self._ended_at + self.grace
        return self.sender.deadline


def send(mav: Any, target_sysid: int, out: list[Outgoing]) -> None:
    """The sender's messages on a link (a pymavlink MAVLink object)."""
    for o in out:
        if isinstance(o, SendCount):
            mav.mission_count_send(target_sysid, COMPANION_COMPID, o.count,
                                   MAV_MISSION_TYPE_MISSION)
        elif isinstance(o, SendItem):
            it = o.item
            mav.mission_item_int_send(target_sysid, COMPANION_COMPID, o.seq, it.frame,
                                      it.command, 0, 0, it.param1, it.param2, it.param3,
                                      it.param4, 0, 0, it.z, MAV_MISSION_TYPE_MISSION)
