"""A job on the wire: the job as MAVLink mission items, and the mission protocol that carries
them from the ground station to the companion (docs/jobs.md, docs/contract.md).

One MISSION_ITEM_INT per fact, frame MAV_FRAME_MISSION, the commands of `protocol.JobItem`:

    PIPE      param1 diameter_m, param2 gear_height_m (NaN: none)
    KEEP_OUT  param1 from_deg, param2 to_deg (the companion names them "keep-out 1", ...)
    JOB       param1 dwell tolerance_deg, param2 hold_s, param3 timeout_s, param4 passes
    SEGMENT   param1 from_deg, param2 to_deg, param3 direction, param4 rate_deg_s,
              z stop_every_deg (NaN: none)
    STOP      param1 angle_deg, a stop of the latest SEGMENT

`encode` turns a job into items; `to_mapping` turns items back into the mapping a job file
holds, so that job.py validates what arrived and names every refusal by its key exactly as
for a file (`job.segments[1].stops_deg[0]: ...`). The parameters are float32 on the wire
(`encode` rounds them as the wire does); the receiving end reads each back as the shortest
decimal that float32 holds (`decimal`), so a value of up to six significant digits, as a
person types it into a file, arrives exactly: 0.16 m stays 0.16, not 0.1599999964 (which
the diameter's range would refuse). The job's name and the sectors' names do not travel.

`JobSender` (the ground station) and `JobReceiver` (the companion) are the two ends of the
mission upload as pure state machines: messages in (with the time), what to send out.

    GCS  MISSION_COUNT(n) ->                <- MISSION_REQUEST_INT(0)
         MISSION_ITEM_INT(0) ->   ...        <- MISSION_REQUEST_INT(n-1)
         MISSION_ITEM_INT(n-1) ->            <- MISSION_ACK(result of loading the job)

Each end waits MISSION_TIMEOUT_S for the other, then sends its last message again, up to
MISSION_RETRIES times, then gives up (the sender with a named error, the receiver with
MISSION_ACK OPERATION_CANCELLED). A new MISSION_COUNT restarts a transfer; an item out of
sequence is requested again; the final item arriving again after the ACK was lost is
answered with the same ACK.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import struct
from dataclasses import dataclass, field
from typing import Any

from .job import JobFile, from_mapping
from .protocol import (
    JOB_MAX_ITEMS,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_MISSION,
    MISSION_RETRIES,
    MISSION_TIMEOUT_S,
    JobItem,
    MissionResult,
)

NAN = math.nan


FLOAT32_DIGITS = 9  # significant digits that tell any two float32 values apart


def float32(value: float) -> float:
    """`value` as a MISSION_ITEM_INT float parameter carries it."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def decimal(wire: float) -> float:
    """The shortest decimal whose float32 is `wire` (NaN and infinities as they are)."""
    if not math.isfinite(wire):
        return wire
    for digits in range(1, FLOAT32_DIGITS + 1):
        shortest = float(f"{wire:.{digits}g}")
        with contextlib.suppress(OverflowError):  # rounded up past float32's largest
            if float32(shortest) == wire:
                return shortest
    return wire


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT's content (its seq is its place in the list)."""

    command: int
    param1: float = NAN
    param2: float = NAN
    param3: float = NAN
    param4: float = NAN
    z: float = NAN
    frame: int = MAV_FRAME_MISSION

    def same(self, other: MissionItem) -> bool:
        """Equal, NaN equal to NaN (a NaN parameter means "none")."""
        def eq(a: float, b: float) -> bool:
            return a == b or (math.isnan(a) and math.isnan(b))
        return self.command == other.command and self.frame == other.frame and all(
            eq(getattr(self, k), getattr(other, k)) for k in _FLOATS)


_FLOATS = ("param1", "param2", "param3", "param4", "z")


def _item(command: JobItem, *params: float, z: float = NAN) -> MissionItem:
    p = [float32(float(v)) for v in params] + [NAN] * (4 - len(params))
    return MissionItem(int(command), p[0], p[1], p[2], p[3], float32(z))


def _none_as_nan(value: float | None) -> float:
    return NAN if value is None else value


def encode(job: JobFile) -> tuple[MissionItem, ...]:
    """The job as mission items, in the order the companion reads them."""
    items = [_item(JobItem.PIPE, job.pipe.diameter_m, _none_as_nan(job.pipe.gear_height_m))]
    items += [_item(JobItem.KEEP_OUT, k.from_deg, k.to_deg) for k in job.keep_out]
    d = job.job.dwell
    items.append(_item(JobItem.JOB, d.tolerance_deg, d.hold_s, d.timeout_s, job.job.passes))
    for seg in job.job.segments:
        items.append(_item(JobItem.SEGMENT, seg.from_deg, seg.to_deg, seg.direction,
                           seg.rate_deg_s, z=_none_as_nan(seg.stop_every_deg)))
        items += [_item(JobItem.STOP, s) for s in seg.stops_deg]
    return tuple(items)


class JobTransferError(ValueError):
    """The items do not form a job (an unknown command, a STOP before any SEGMENT, ...);
    the message names the item by its sequence number."""


def keep_out_name(index: int) -> str:
    """The name the companion gives the sector at `index` (names do not travel)."""
    return f"keep-out {index + 1}"


def _integral(value: float) -> float | int:
    """An integer field's value: an int when it is one, else the float for job.py to
    refuse by its key ("must be int")."""
    return int(value) if math.isfinite(value) and value == int(value) else value


def to_mapping(items: tuple[MissionItem, ...] | list[MissionItem]) -> dict[str, Any]:
    """Mission items -> the mapping a job file holds (for job.from_mapping)."""
    pipe: dict[str, Any] | None = None
    job: dict[str, Any] | None = None
    keep_out: list[dict[str, Any]] = []
    segments: list[dict[str, Any]] = []
    for seq, wire in enumerate(items):
        where = f"mission item {seq}"
        it = dataclasses.replace(wire, **{k: decimal(getattr(wire, k)) for k in _FLOATS})
        if it.frame != MAV_FRAME_MISSION:
            raise JobTransferError(f"{where}: frame {it.frame}, a job item has frame "
                                   f"MAV_FRAME_MISSION ({MAV_FRAME_MISSION})")
        if it.command == JobItem.PIPE:
            if pipe is not None:
                raise JobTransferError(f"{where}: a second PIPE item")
            pipe = {"diameter_m": it.param1,
                    "gear_height_m": None if math.isnan(it.param2) else it.param2}
        elif it.command == JobItem.KEEP_OUT:
            keep_out.append({"from_deg": it.param1, "to_deg": it.param2,
                             "name": keep_out_name(len(keep_out))})
        elif it.command == JobItem.JOB:
            if job is not None:
                raise JobTransferError(f"{where}: a second JOB item")
            job = {"dwell": {"tolerance_deg": it.param1, "hold_s": it.param2,
                             "timeout_s": it.param3},
                   "passes": _integral(it.param4)}
        elif it.command == JobItem.SEGMENT:
            seg: dict[str, Any] = {"from_deg": it.param1, "to_deg": it.param2,
                                   "direction": _integral(it.param3),
                                   "rate_deg_s": it.param4}
            if not math.isnan(it.z):
                seg["stop_every_deg"] = it.z
            segments.append(seg)
        elif it.command == JobItem.STOP:
            if not segments:
                raise JobTransferError(f"{where}: a STOP before any SEGMENT")
            segments[-1].setdefault("stops_deg", []).append(it.param1)
        else:
            raise JobTransferError(f"{where}: command {it.command} is not a job item "
                                   f"({min(JobItem)}-{max(JobItem)})")
    if job is None:
        raise JobTransferError("no JOB item (dwell and passes)")
    job["segments"] = segments
    out: dict[str, Any] = {"job": job, "keep_out": keep_out}
    if pipe is not None:  # else job.py names the missing key
        out["pipe"] = pipe
    return out


def decode(items: tuple[MissionItem, ...] | list[MissionItem]) -> JobFile:
    """Mission items -> the validated job; JobTransferError or job.py's ConfigError."""
    return from_mapping(to_mapping(items))


# --- what the two ends send ------------------------------------------------------------------
@dataclass(frozen=True)
class SendCount:
    count: int


@dataclass(frozen=True)
class SendItem:
    seq: int
    item: MissionItem


@dataclass(frozen=True)
class RequestItem:
    seq: int


@dataclass(frozen=True)
class SendAck:
    result: MissionResult
    mission_type: int = MAV_MISSION_TYPE_MISSION


Outgoing = SendCount | SendItem | RequestItem | SendAck


# --- the ground station's end ----------------------------------------------------------------
@dataclass(frozen=True)
class UploadOutcome:
    """How an upload ended: the companion's MISSION_ACK, or none (`timed_out`, `error`)."""

    result: MissionResult | int | None
    error: str = ""  # which step timed out, when result is None

    @property
    def accepted(self) -> bool:
        return self.result == MissionResult.ACCEPTED


class JobSender:
    """Upload `items`: `start()` once, then feed every MISSION_REQUEST(_INT) and MISSION_ACK
    from the companion and `poll` regularly; send what each returns. `outcome` is set when
    the upload has ended."""

    def __init__(self, items: tuple[MissionItem, ...], timeout_s: float = MISSION_TIMEOUT_S,
                 retries: int = MISSION_RETRIES) -> None:
        self.items = items
        self.timeout_s = timeout_s
        self.retries = retries
        self.outcome: UploadOutcome | None = None
        self._last: Outgoing = SendCount(len(items))
        self._deadline = math.inf
        self._resends = 0
        self.requested: int | None = None  # the latest item asked for

    @property
    def deadline(self) -> float:
        """When `poll` resends or gives up (inf once ended)."""
        return self._deadline

    @property
    def waiting_for(self) -> str:
        """The answer awaited, in words (for the operator when it never comes)."""
        if self.requested is None:
            return "MISSION_REQUEST for item 0 (after MISSION_COUNT)"
        if self.requested + 1 < len(self.items):
            return f"MISSION_REQUEST for item {self.requested + 1}"
        return "MISSION_ACK (after the last item)"

    def start(self, now: float) -> list[Outgoing]:
        return self._send(self._last, now)

    def _send(self, out: Outgoing, now: float, resend: bool = False) -> list[Outgoing]:
        self._last = out
        self._deadline = now + self.timeout_s
        if not resend:
            self._resends = 0
        return [out]

    def on_request(self, seq: int, now: float) -> list[Outgoing]:
        if self.outcome is not None or not 0 <= seq < len(self.items):
            return []
        self.requested = seq
        return self._send(SendItem(seq, self.items[seq]), now)

    def on_ack(self, result: int, now: float) -> None:
        if self.outcome is not None:
            return
        try:
            known: MissionResult | int = MissionResult(result)
        except ValueError:
            known = result
        self.outcome = UploadOutcome(known)
        self._deadline = math.inf

    def poll(self, now: float) -> list[Outgoing]:
        if self.outcome is not None or now < self._deadline:
            return []
        if self._resends >= self.retries:
            self.outcome = UploadOutcome(None, f"no {self.waiting_for} after "
                                               f"{self.retries + 1} tries, "
                                               f"{self.timeout_s:g} s each")
            return []
        self._resends += 1
        return self._send(self._last, now, resend=True)


# --- the companion's end ---------------------------------------------------------------------
@dataclass(frozen=True)
class Received:
    """A transfer completed: the items, in order, for the shell to load and answer."""

    items: tuple[MissionItem, ...]


@dataclass
class JobReceiver:
    """Receive a job: feed MISSION_COUNT / MISSION_ITEM_INT / MISSION_CLEAR_ALL from the
    ground station and `poll` regularly; send what each returns. A completed transfer comes
    back as `Received`; the shell loads it and calls `answer(result)` for the MISSION_ACK."""

    timeout_s: float = MISSION_TIMEOUT_S
    retries: int = MISSION_RETRIES
    max_items: int = JOB_MAX_ITEMS
    count: int | None = None  # None: no transfer in progress
    _items: list[MissionItem] = field(default_factory=list)
    _deadline: float = math.inf
    _resends: int = 0
    _completed_count: int | None = None  # the last transfer's count, to re-ack its last item
    _last_result: MissionResult | None = None

    @property
    def receiving(self) -> bool:
        return self.count is not None

    def on_count(self, count: int, mission_type: int, now: float
                 ) -> list[Outgoing | Received]:
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [SendAck(MissionResult.UNSUPPORTED, mission_type)]
        if count > self.max_items or count < 0:
            self.count = None
            return [SendAck(MissionResult.NO_SPACE)]
        self.count, self._items = count, []  # a new count restarts any transfer
        self._completed_count, self._last_result = None, None
        if count == 0:
            return self._complete()
        return self._request(now)

    def _request(self, now: float, resend: bool = False) -> list[Outgoing | Received]:
        self._deadline = now + self.timeout_s
        if not resend:
            self._resends = 0
        return [RequestItem(len(self._items))]

    def on_item(self, seq: int, item: MissionItem, mission_type: int, now: float
                ) -> list[Outgoing | Received]:
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return []
        if self.count is None:
            # The ACK of the last transfer was lost and its sender sent the last item again.
            if self._last_result is not None and self._completed_count is not None \
                    and seq == self._completed_count - 1:
                return [SendAck(self._last_result)]
            return []
        if seq != len(self._items):
            return self._request(now)  # lost or out of sequence: ask again for the one due
        self._items.append(item)
        if len(self._items) == self.count:
            return self._complete()
        return self._request(now)

    def _complete(self) -> list[Outgoing | Received]:
        items = tuple(self._items)
        self._completed_count, self.count, self._items = self.count, None, []
        self._deadline = math.inf
        return [Received(items)]

    def answer(self, result: MissionResult) -> list[Outgoing | Received]:
        """The result of loading the received job, as the transfer's MISSION_ACK."""
        self._last_result = result
        return [SendAck(result)]

    def on_clear_all(self, mission_type: int) -> bool:
        """MISSION_CLEAR_ALL: cancels a transfer in progress. True when it is for jobs (the
        shell then asks the loop to clear a loaded job and acks with its answer)."""
        if mission_type not in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
            return False
        self.count, self._items, self._deadline = None, [], math.inf
        self._completed_count, self._last_result = None, None
        return True

    def poll(self, now: float) -> list[Outgoing | Received]:
        if self.count is None or now < self._deadline:
            return []
        if self._resends >= self.retries:
            self.count, self._items, self._deadline = None, [], math.inf
            return [SendAck(MissionResult.OPERATION_CANCELLED)]
        self._resends += 1
        return self._request(now, resend=True)
