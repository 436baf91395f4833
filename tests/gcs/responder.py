"""A tiny stand-in companion on loopback, to test the GCS shells in isolation.

It speaks only the Node <-> GCS part of the contract: HEARTBEAT from (S, 191) with the
regime as custom_mode, COMMAND_ACK to every COMMAND_LONG addressed to (S, 191), and a
STATUSTEXT with the reason on refusal; a job uploaded by the mission protocol is received
with job_transfer's JobReceiver and answered by `job_policy`; `values` and `job_texts` are
sent with each heartbeat. The end-to-end tests use the real `bimppi link`.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from bimppi_link import texts
from bimppi_link.job import JobFile
from bimppi_link.job_transfer import JobReceiver, Received, RequestItem, SendAck, decode
from bimppi_link.link.job_link import item_of
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    COMPANION_COMPID,
    DEFAULT_GCS_SYSID,
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAV_TYPE_ONBOARD_CONTROLLER,
    MissionResult,
)

Policy = Callable[[Any], tuple[int | None, str | None]]  # None result: stay silent
JobPolicy = Callable[[JobFile], tuple[MissionResult | None, str | None]]


def accept_all(_msg: Any) -> tuple[int | None, str | None]:
    return MAV_RESULT_ACCEPTED, None


def accept_job(_job: JobFile) -> tuple[MissionResult | None, str | None]:
    return MissionResult.ACCEPTED, None


class FakeCompanion:
    def __init__(self, policy: Policy = accept_all, sysid: int = 1,
                 gcs_sysid: int = DEFAULT_GCS_SYSID, key: bytes | None = None,
                 reason_first: bool = False, job_policy: JobPolicy = accept_job,
                 values: dict[str, float] | None = None,
                 job_texts: tuple[str, ...] = ()) -> None:
        self.port = free_udp_port()
        self.job_policy = job_policy
        self.receiver = JobReceiver()
        self.jobs: list[JobFile] = []  # every job received whole
        self.mission: list[Any] = []  # every MISSION_* message received
        self.values = dict(values or {})
        self.job_texts = job_texts
        self.policy = policy
        self.sysid = sysid
        self.gcs_sysid = gcs_sysid
        self.regime = 0
        self.reason_first = reason_first
        self.key = key
        self.received: list[Any] = []
        self._stop = threading.Event()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}",
                                               source_system=sysid,
                                               source_component=COMPANION_COMPID,
                                               dialect="ardupilotmega")
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True,
                                    allow_unsigned_callback=lambda _m, _i: True)
        self.thread = threading.Thread(target=self._run, daemon=True)

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def __enter__(self) -> FakeCompanion:
        self.thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self.thread.join(5)
        self.conn.close()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:  # udpin: a no-op until the GCS has spoken
                next_hb = now + 0.2
                self._heartbeat()
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and self.job_texts:  # once, now that the station is known
                for text in self.job_texts:
                    self._reason(text, MAV_SEVERITY_INFO)
                self.job_texts = ()
            self._mission(msg, now)
            if msg is None or msg.get_type() != "COMMAND_LONG":
                continue
            if msg.target_system != self.sysid or msg.target_component != COMPANION_COMPID:
                continue
            self.received.append(msg)
            if self.key is not None and not getattr(msg, "_signed", False):
                self._answer(msg, MAV_RESULT_DENIED, "unsigned command (signing is required)")
                continue
            if msg.get_srcSystem() != self.gcs_sysid:
                self._answer(msg, MAV_RESULT_DENIED,
                             f"sysid {msg.get_srcSystem()} is not the GCS")
                continue
            result, reason = self.policy(msg)
            if result is None:
                continue
            if result == MAV_RESULT_ACCEPTED and msg.command == MAV_CMD_DO_SET_MODE:
                self.regime = int(msg.param2)
            self._answer(msg, result, reason)

    def _heartbeat(self) -> None:
        with contextlib.suppress(OSError):  # no peer yet
            self.conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
                                         MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.regime, 4)
            for name, value in self.values.items():
                self.conn.mav.named_value_float_send(0, name.encode(), value)

    def _mission(self, msg: Any | None, now: float) -> None:
        """The job transfer, as the companion's end does it (job_transfer.JobReceiver)."""
        if msg is None:
            out = self.receiver.poll(now)
        elif msg.get_type() == "MISSION_COUNT" and msg.target_component == COMPANION_COMPID:
            self.mission.append(msg)
            out = self.receiver.on_count(msg.count, msg.mission_type, now)
        elif msg.get_type() == "MISSION_ITEM_INT" and msg.target_component == COMPANION_COMPID:
            self.mission.append(msg)
            out = self.receiver.on_item(msg.seq, item_of(msg), msg.mission_type, now)
        else:
            return
        for o in out:
            if isinstance(o, Received):
                job = decode(o.items)
                self.jobs.append(job)
                result, reason = self.job_policy(job)
                if result is None:
                    continue  # silent: no MISSION_ACK
                if reason:
                    self._reason(reason)
                out.extend(self.receiver.answer(result))
            elif isinstance(o, RequestItem):
                self.conn.mav.mission_request_int_send(self.gcs_sysid, 190, o.seq, 0)
            elif isinstance(o, SendAck):
                self.conn.mav.mission_ack_send(self.gcs_sysid, 190, o.result, o.mission_type)

    def _answer(self, msg: Any, result: int, reason: str | None) -> None:
        if reason and self.reason_first:
            self._reason(reason)
        self.conn.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                       msg.get_srcComponent())
        if reason and not self.reason_first:
            self._reason(reason)

    def _reason(self, reason: str, severity: int = MAV_SEVERITY_WARNING) -> None:
        """As the companion sends it: chunked when longer than one STATUSTEXT."""
        self._text_id = texts.next_text_id(getattr(self, "_text_id", 0))
        for chunk, text_id, seq in texts.chunks(reason, self._text_id):
            self.conn.mav.statustext_send(severity, chunk, text_id, seq)
