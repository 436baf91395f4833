"""The companion daemon: one thread, one select loop, the inspection loop wired to the sockets.

    ATTITUDE (socket) -> InspectionLoop.attitude -> Frame -> SET_ACTUATOR_CONTROL_TARGET

Everything between the sockets is the pure `InspectionLoop` (inspection_loop.py: the angle
tracker, the mode machine, the pipeline, the supervisor, the delay predictor); this module
only does I/O: identity, message intervals, link supervision, GCS command authorisation
(sysid, addressing, signing), statistics, logs, the resume file (resume_file.py) and the
systemd watchdog. Every input path survives garbage: a message that cannot be handled is
counted and dropped, never allowed to stop the stream.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import select
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .. import accounting, texts
from ..angle import Verdict
from ..config import Config
from ..events import (
    AngleReanchored,
    AutopilotRebooted,
    CommandMode,
    Escalated,
    LoopEvent,
    PersistEstimate,
    PersistJob,
    PersistPlan,
    SampleRefused,
    SamplesValidAgain,
    Say,
    StopRecorded,
    TriggerPayload,
    refusal_text,
)
from ..gcs.coverage import stops_csv
from ..inspection_loop import AttitudeSample, Frame, InspectionLoop, ResumeState
from ..job_runner import progress
from ..modes import ModeManager, Telemetry
from ..protocol import (
    ACTUATOR_GROUP,
    AUTOPILOT_COMPID,
    CAMERA_COMPID,
    COMPANION_COMPID,
    DEFAULT_SYSID,
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_DO_SET_SERVO,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_ERROR,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_NOTICE,
    MAV_SEVERITY_WARNING,
    MAV_TYPE_GCS,
    MAV_TYPE_ONBOARD_CONTROLLER,
    MSG_ACTUATOR_CONTROL_TARGET,
    MSG_ATTITUDE,
    MSG_RC_CHANNELS,
    MSG_SERVO_OUTPUT_RAW,
    TEXT_STREAM_LOST,
    CompanionValue,
)
from . import catch_up, mav, resume_file, signing
from .command_gate import CommandGate, addressed_to_us, command_name
from .disk_writer import DiskWriter
from .hot_codec import FrameEncoder
from .job_link import JobLink
from .link_watch import LinkWatch
from .logs import Logs
from .loop_stats import LoopStats, companion_values
from .payload import PayloadAnswer, PayloadCommand, PayloadTrigger
from .settings import CompanionSettings
from .silence import SilenceWatch, waiting_for
from .stalls import Stall, StallMonitor
from .watchdog import Notifier

log = logging.getLogger("bimppi.link")
_TLOG_STAMP = struct.Struct(">Q").pack  # a .tlog record's prefix: wall time, us, big-endian
_NO_LABEL = contextlib.nullcontext()


_REPORT_DONE = object()  # what next() gives for a finished report
# NAMED_VALUE_FLOATs of the second's report sent in one loop round (about 30 us each with
# pymavlink): a few per round keep every round well inside a 400 Hz sample period.
STATS_VALUES_PER_ROUND = 6


def _unlabelled(_label: str) -> contextlib.nullcontext[None]:
    return _NO_LABEL

# At shutdown, how long the disk writer may take to finish what it was handed: beyond
# it the disk is taken as stuck (systemd's stop timeout must not be spent waiting on it).
DISK_CLOSE_TIMEOUT_S = 3.0
STOPS_CSV = "coverage.csv"  # a job's stop records, in the log directory (docs/jobs.md)
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
LIVE_RATE_HZ = 10.0  # the reference, angle and torque to the ground station

class Node:
    """The companion node. `run()` until `stop()` (or SIGTERM in the CLI)."""

    def __init__(self, settings: CompanionSettings, cfg: Config,
                 controller_kind: str | None = None) -> None:
        self.settings = settings
        self.cfg = cfg
        self.controller_kind = controller_kind or settings.controller or cfg.controller.kind
        self.loop = InspectionLoop.build(cfg, settings, self.controller_kind)
        self._next_live = 0.0
        self.stats = LoopStats()
        self.notifier = Notifier()
        # every file write after this point goes through the writer, off the loop thread
        self.disk = DiskWriter()
        self.logs = Logs(settings.logs, self.disk)
        self.state_file = settings.resolved_state_file()
        self.payload = PayloadTrigger(settings.payload)
        self.stops_csv = Path(settings.logs.dir) / STOPS_CSV if settings.logs.dir else None
        self._stop = False

        ls = settings.link
        self.loop.sysid = ls.sysid  # configured, or learned from the first HEARTBEAT
        initial = self.sysid or DEFAULT_SYSID
        self.ap = mav.open_link(ls.autopilot_url, sysid=initial, compid=COMPANION_COMPID,
                                baud=ls.baud, name="autopilot", hot_attitude=True)
        self.gcs = mav.open_link(ls.gcs_url, sysid=initial, compid=COMPANION_COMPID,
                                 baud=ls.baud, name="GCS") if ls.gcs_url else None
        self._frame_encoder = FrameEncoder(self.ap.mav)
        self.links = [self.ap] + ([self.gcs] if self.gcs is not None else [])
        self.command_link = self.gcs if self.gcs is not None else self.ap
        self.signer: signing.SignatureChecker | None = None
        if ls.signing_key_file:
            # Not pymavlink's own check: it can be poisoned by one forged frame (signing.py).
            stamps = settings.resolved_signing_timestamps_file()
            self.signer = signing.SignatureChecker(
                mav.load_signing_key(ls.signing_key_file),
                signing.TimestampStore(stamps) if stamps is not None else None)
            self.signer.install(self.command_link)
        self.gate = CommandGate(ls.gcs_sysid, self.command_link, self.signer)
        self.jobs = JobLink(self.loop, self.gate, self._text)
        self._tlog = self.logs.tlog_file()

        self._last_att_wall: float | None = None
        self._stale_reported = False
        self.loop.resume_from(resume_file.read(self.state_file))
        self._regime_sent = self.machine.regime
        streams = settings.streams
        self._catch_up, self._catch_up_budget = streams.catch_up_samples, streams.catch_up_budget
        self._period_us = 1e6 / streams.attitude_hz
        self._compute_avg_us = 0.0  # the inspection loop's time a sample, lately (catch_up)
        self._send_s = 0.0  # the latest frame's send, s (not the loop's compute)
        self._stream_rates = {MSG_ATTITUDE: streams.attitude_hz,
                              MSG_RC_CHANNELS: streams.rc_channels_hz,
                              MSG_SERVO_OUTPUT_RAW: streams.servo_output_hz}
        # (no request for ACTUATOR_CONTROL_TARGET: the echo goes with SERVO_OUTPUT_RAW, and
        # ArduCopter answers DENIED for id 140)
        self.watch = LinkWatch(ls.heartbeat_timeout_s, streams.check_s,
                               tuple(self._stream_rates))
        self._next_hb = 0.0
        self._next_stats = 0.0
        self._next_stats_log = 0.0
        self._report: Iterator[None] | None = None  # the second's report, a step a round
        self._next_watchdog = 0.0
        self._stats_wall = time.monotonic()
        self._start_wall = time.monotonic()
        self._next_stall_log = 0.0
        self._stalls_unlogged = 0
        self._stalls = StallMonitor(ls.stall_log_ms / 1e3, report=self._report_stall) \
            if ls.stall_log_ms is not None else None
        # What a slow sample was doing: the monitor's labels, or nothing when it is off.
        self._doing = self._stalls.doing if self._stalls is not None else _unlabelled
        self._silence = SilenceWatch(ls.silence_warning_s, ls.silence_repeat_s,
                                     self._start_wall)
        self._text_id = 0
        self._texts = texts.TextLimiter()
        # texts said while a link reached nobody, said again when it does (texts.Backlog)
        self._unheard = {link: texts.Backlog() for link in self.links}
        self._backlogged = False
        self._dropped_logged = 0
        self._fds = self._select_fds()

    @property
    def machine(self) -> ModeManager:
        return self.loop.machine

    @property
    def tel(self) -> Telemetry:
        return self.loop.tel

    @property
    def sysid(self) -> int | None:
        """The autopilot's system id (ours too); the loop's, so the resume check uses it."""
        return self.loop.sysid

    # --- lifecycle --------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def run(self, duration: float | None = None) -> None:
        end = None if duration is None else time.monotonic() + duration
        # Everything loaded so far (numpy, pymavlink, the config) lives for the whole
        # run: take it out of the collector's scans, or a full collection can stall the loop
        # for tens of ms, longer than the autopilot's INSP_TMO_MS allows.
        gc.collect()
        gc.freeze()
        log.info("companion up: autopilot %s%s, vehicle config %s, controller %s, "
                 "attitude %.0f Hz", self.settings.link.autopilot_url,
                 f", GCS {self.settings.link.gcs_url}" if self.gcs else "",
                 self.settings.vehicle_config or "paper (shipped default)",
                 self.controller_kind, self.settings.streams.attitude_hz)
        self.notifier.ready("waiting for the autopilot")
        self._fds = self._select_fds()  # a transport may have been replaced since __init__
        try:
            while not self._stop and (end is None or time.monotonic() < end):
                self.poll_once(0.01)
        finally:
            self.notifier.stopping()
            if self.signer is not None:
                self.signer.flush(force=True)
            self._write_state_file(self.loop.resume_state())
            self.logs.close()
            self.disk.close(DISK_CLOSE_TIMEOUT_S)
            log.info("companion stopped (%d frames sent)", self.stats.frames_total)

    def _select_fds(self) -> list[int] | None:
        """Every link's descriptor for select, or None if a link has none (then poll)."""
        fds = [fd for fd in (getattr(c, "fd", None) for c in self.links) if fd is not None]
        return fds if fds and len(fds) == len(self.links) else None

    def poll_once(self, timeout_s: float) -> None:
        """One round of the loop: wait up to `timeout_s` for input, handle what arrived,
        then the periodic work (run() repeats it; benchmarks/bench_sample.py drives it)."""
        fds = self._fds
        ready: list[int] | None = None  # None: every link may have input
        if fds is not None:
            try:
                ready = select.select(fds, [], [], timeout_s)[0]
            except (OSError, ValueError):
                time.sleep(0.001)
        else:
            time.sleep(0.001)
        for conn in self.links:
            # A datagram link select found silent has nothing waiting: no receive.
            # A byte stream is always asked: its receive also reopens it.
            if ready is not None and conn.fd in ready and conn.transport.datagrams:
                self._drain(conn, readable=True)
            elif ready is None or not conn.transport.datagrams:
                self._drain(conn)
        self._periodic(time.monotonic())

    def close(self) -> None:
        self.disk.close(DISK_CLOSE_TIMEOUT_S)  # (run() did, unless it never ran)
        if self._stalls is not None:
            self._stalls.close()  # its GC hook
        for conn in self.links:
            with contextlib.suppress(Exception):
                conn.close()

    def _drain(self, conn: Any, readable: bool = False) -> None:
        """Everything queued on a link, in order. Queued ATTITUDE samples each get their
        own frame, in order (the contract's frame per sample; the law integrates each), as
        many older than the newest as catch_up.older_to_answer allows: beyond that each
        older frame would only delay the newest one's, so those samples feed the angle
        tracker and are counted as skipped. `readable`: select said so."""
        tlog = self._tlog if conn is self.ap else None
        try:
            # bounded: periodic work must still run under a flood
            batch = conn.recv_batch(readable=True) if readable else conn.recv_batch()
        except Exception as exc:
            self._garbage(f"receive error: {exc!r}")
            return
        answer_from = -1  # the oldest queued ATTITUDE that gets a frame
        if conn is self.ap and len(batch) > 1:  # (one message: nothing queued behind it)
            # The newest and as many older as may be answered: fewer queued, all of them.
            left = 1 + catch_up.older_to_answer(self._catch_up, self._catch_up,
                                                self._catch_up_budget, self._period_us,
                                                self._compute_avg_us)
            for i in range(len(batch) - 1, -1, -1):
                if batch[i].get_type() == "ATTITUDE":
                    answer_from = i
                    left -= 1
                    if left == 0:
                        break
        stamp = _TLOG_STAMP(int(time.time() * 1e6)) if tlog is not None else b""
        for i, msg in enumerate(batch):
            try:
                mtype = msg.get_type()
                if tlog is not None and mtype != "BAD_DATA":
                    tlog.write(stamp + msg.get_msgbuf())
                if mtype == "ATTITUDE" and i < answer_from and conn is self.ap:
                    self.stats.skipped += 1
                    self._track_only(msg)
                    continue
                self._handle(msg, conn)
            except Exception as exc:
                self._garbage(f"error handling {msg.get_type()}: {exc!r}")

    def _garbage(self, why: str) -> None:
        self.stats.garbage += 1
        if self.stats.garbage <= 5 or self.stats.garbage % 1000 == 0:
            log.warning("dropped input (%d so far): %s", self.stats.garbage, why)

    # --- dispatch ---------------------------------------------------------------------------
    def _handle(self, msg: Any, conn: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN"):
            self.stats.garbage += 1
            return
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype == "COMMAND_LONG":
            self._on_command(msg, conn, src, comp)
            return
        if mtype.startswith("MISSION_") and conn is self.command_link \
                and self.jobs.handle(msg, conn, self.sysid, time.monotonic()):
            return
        if comp == CAMERA_COMPID and conn is self.ap:
            if self.sysid is not None and src == self.sysid:
                self._on_camera(msg, mtype)
            return
        if comp != AUTOPILOT_COMPID or conn is not self.ap:
            return
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, src)
            return
        if self.sysid is None or src != self.sysid:
            return
        now = time.monotonic()
        self.watch.heard(now)
        if mtype == "ATTITUDE":
            self._on_attitude(msg)
        elif mtype == "RC_CHANNELS":
            self.watch.seen(MSG_RC_CHANNELS, now)
            self.loop.rc_channels(msg.chan3_raw)
        elif mtype == "SERVO_OUTPUT_RAW":
            self.watch.seen(MSG_SERVO_OUTPUT_RAW, now)
        elif mtype == "ACTUATOR_CONTROL_TARGET":
            self.watch.seen(MSG_ACTUATOR_CONTROL_TARGET, now)
            self._act(self.loop.echo(int(msg.time_usec), msg.controls, int(msg.group_mlx)))
        elif mtype == "COMMAND_ACK":
            self._on_ack(msg)
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else str(msg.text)
            # A HOLD is the operator's business: WARNING (an INFO line is lost in the journal).
            log.log(logging.WARNING if text.startswith(TEXT_STREAM_LOST) else logging.INFO,
                    "autopilot: %s", text)
            self._act(self.loop.autopilot_text(text))

    # --- autopilot --------------------------------------------------------------------------
    def _on_heartbeat(self, msg: Any, src: int) -> None:
        if msg.type in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER) \
                or msg.autopilot == MAV_AUTOPILOT_INVALID:
            return
        now = time.monotonic()
        if self.sysid is None:
            self._learn_sysid(src)
        elif src != self.sysid:
            return
        came_up, gap = self.watch.heartbeat(now)
        if came_up:
            log.info("autopilot sysid %d heard%s: requesting streams", src,
                     "" if gap is None else f" again after {gap:.1f} s")
            self._request_streams(now, force=True)
        tel = self.tel
        mode, armed = int(msg.custom_mode), bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        if mode != tel.mode or armed != tel.armed:
            log.info("autopilot mode %s%s", mav.mode_name(mode), " armed" if armed else "")
        self._act(self.loop.heartbeat(mode, armed))

    def _learn_sysid(self, sysid: int) -> None:
        self.loop.sysid = sysid
        for conn in self.links:
            conn.mav.srcSystem = sysid
        log.info("learned autopilot sysid %d; companion is (%d, %d)", sysid, sysid,
                 COMPANION_COMPID)

    def _request_streams(self, now: float, force: bool = False,
                         only: tuple[int, ...] | None = None) -> None:
        if self.sysid is None:
            return
        ids = tuple(m for m in self._stream_rates if only is None or m in only)
        for msg_id in ids:
            self.ap.mav.command_long_send(self.sysid, AUTOPILOT_COMPID,
                                          MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                          1e6 / self._stream_rates[msg_id], 0, 0, 0, 0, 0)
        self.watch.requested(ids, now, forget_seen=force)

    def _on_ack(self, msg: Any) -> None:
        if msg.command == MAV_CMD_DO_SET_MODE:
            self._act(self.loop.mode_ack(msg.result))
        elif msg.command in (MAV_CMD_DO_SET_RELAY, MAV_CMD_DO_SET_SERVO):
            self._payload_answer(self.payload.ack(msg.command, msg.result, AUTOPILOT_COMPID,
                                                  time.monotonic()))
        elif msg.command == MAV_CMD_SET_MESSAGE_INTERVAL and msg.result != MAV_RESULT_ACCEPTED:
            log.warning("autopilot refused a message interval (result %d)", msg.result)

    # --- a job's payload (payload.py) ----------------------------------------------------
    def _on_camera(self, msg: Any, mtype: str) -> None:
        if mtype == "COMMAND_ACK":
            self._payload_answer(self.payload.ack(msg.command, msg.result, CAMERA_COMPID,
                                                  time.monotonic()))
        elif mtype == "CAMERA_IMAGE_CAPTURED":
            self._payload_answer(self.payload.captured(int(msg.image_index),
                                                       int(msg.capture_result), CAMERA_COMPID))

    def _payload_answer(self, answer: PayloadAnswer | None) -> None:
        if answer is not None:
            log.info("payload: stop %d: %s", answer.stop, answer.text)
            self._act(self.loop.payload_answer(answer.stop, answer.text))

    def _send_payload(self, command: PayloadCommand) -> None:
        if self.sysid is None:
            return
        self.ap.mav.command_long_send(self.sysid, command.component, command.command,
                                      command.confirmation, *command.params)

    def _write_stop(self, event: StopRecorded) -> None:
        """Append the stop's record to the stops CSV (a new file with a job's first stop)."""
        path, runner = self.stops_csv, self.machine.job
        if path is None or runner is None:
            return
        tolerance = runner.job.job.dwell.tolerance_deg
        first = event.done == 1

        def append() -> None:  # on the disk writer
            fresh = first or not path.exists()
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                with path.open("w" if fresh else "a", encoding="utf-8") as f:
                    f.write(stops_csv([event.record], tolerance, header=fresh))
            except OSError as exc:
                log.warning("cannot write %s: %s", path, exc)

        self.disk.submit(append, STOPS_CSV)

    # --- the per-sample path ----------------------------------------------------------------
    def _on_attitude(self, msg: Any) -> None:
        stalls = self._stalls
        if stalls is None:
            self._answer_attitude(msg)
            return
        stalls.start()
        try:
            self._answer_attitude(msg)
        finally:
            stalls.finish()

    def _report_stall(self, stall: Stall) -> None:
        # At most one line a second: a descheduled process must not also flood its journal.
        now = time.monotonic()
        if now < self._next_stall_log:
            self._stalls_unlogged += 1
            return
        self._next_stall_log = now + 1.0
        more = f" (+{self._stalls_unlogged} more since the last)" if self._stalls_unlogged \
            else ""
        self._stalls_unlogged = 0
        log.warning("%s%s", stall.describe(), more)

    def _answer_attitude(self, msg: Any) -> None:
        wall = time.monotonic()
        self.watch.seen(MSG_ATTITUDE, wall)
        stats = self.stats
        self._send_s = 0.0
        c0 = time.perf_counter()
        # The frame leaves from inside the loop, before the sample's bookkeeping there.
        step = self.loop.attitude(AttitudeSample(msg.time_boot_ms, msg.roll, msg.rollspeed,
                                                 time.monotonic_ns() // 1000),
                                  self._send_timed)
        compute_us = (time.perf_counter() - c0 - self._send_s) * 1e6  # the loop's own
        self._compute_avg_us = catch_up.averaged(self._compute_avg_us, compute_us)
        verdict = step.verdict
        if verdict is Verdict.INVALID:
            stats.bad += 1
        elif verdict is Verdict.GLITCH:
            stats.glitches += 1
        if not verdict.usable:
            self._act(step.events)
            return
        if self._stale_reported:
            self._stale_reported = False
            self._text(MAV_SEVERITY_INFO, "attitude fresh again")
        if 0 < step.missed < 1000:
            stats.missed += step.missed
            stats.missed_total += step.missed
        self._last_att_wall = wall
        self._act(step.events)
        stats.samples += 1
        stats.samples_total += 1
        state = step.state.value
        t, phi, rate, sp, out = step.t, step.phi, step.rate, step.setpoint, step.output
        if sp is None or out is None:
            self.logs.idle_sample(t, phi, rate, (time.monotonic() - wall) * 1e3, state)
            return
        if wall >= self._next_live and self.gcs is not None:
            self._send_live(wall, sp.ref, phi, out.torque)
        age_ms = (time.monotonic() - wall) * 1e3
        stats.answered(compute_us, age_ms)
        with self._doing("sample log"):
            self.logs.sample(t, phi, sp.ref, rate, out.torque_demand, out.torque, out.forces,
                             out.pwm, sp.push, out.saturated, out.fault, age_ms, compute_us,
                             state)

    def _track_only(self, msg: Any) -> None:
        """A queued sample older than the one answered: the angle tracker sees it."""
        if msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != AUTOPILOT_COMPID:
            return
        if self.loop.track_only(msg.time_boot_ms, msg.roll, msg.rollspeed) is Verdict.GLITCH:
            self.stats.glitches += 1

    def _send_live(self, wall: float, ref: float, phi: float, torque: float) -> None:
        """The reference, the angle and the torque for the ground station's status and watch
        views, at LIVE_RATE_HZ on the GCS link only (the frames carry them to the autopilot)."""
        self._next_live = wall + 1.0 / LIVE_RATE_HZ
        boot = int((wall - self._start_wall) * 1000) & 0xFFFFFFFF
        send = self.gcs.mav.named_value_float_send
        send(boot, CompanionValue.REF.encode(), ref)
        send(boot, CompanionValue.PHI.encode(), phi)
        send(boot, CompanionValue.TAU.encode(), torque)

    def _send_timed(self, frame: Frame) -> None:
        """The loop's send: the frame out, and its time kept apart from the loop's."""
        s0 = time.perf_counter()
        with self._doing("frame send"):
            self._send_frame(frame)
        self._send_s = time.perf_counter() - s0

    def _send_frame(self, frame: Frame) -> None:
        buf = self._frame_encoder.encode(frame.time_usec, ACTUATOR_GROUP, self.sysid,
                                         AUTOPILOT_COMPID, frame.wire_controls())
        self.ap.write(buf)
        stats = self.stats
        stats.frames += 1
        stats.frames_total += 1
        if self._tlog is not None:
            self._tlog.write(_TLOG_STAMP(int(time.time() * 1e6)) + buf)

    # --- the loop's events ------------------------------------------------------------------
    def _act(self, events: list[LoopEvent]) -> None:
        """Turn the loop's events into messages, files and log lines."""
        for event in events:
            if isinstance(event, Say):
                self._text(event.severity, event.text)
            elif isinstance(event, CommandMode):
                self._command_mode(event.mode)
            elif isinstance(event, PersistPlan):
                self._write_state_file(self.loop.resume_state(event.plan, keep_plan=False))
            elif isinstance(event, PersistJob | PersistEstimate):
                self._write_state_file(self.loop.resume_state())
            elif isinstance(event, TriggerPayload):
                self._send_payload(self.payload.trigger(event.stop, event.sequence,
                                                        time.monotonic()))
            elif isinstance(event, StopRecorded):
                self._write_stop(event)
            elif isinstance(event, SampleRefused):
                self._log_refused(event)
            elif isinstance(event, SamplesValidAgain):
                log.info("attitude valid again after %d bad samples", event.invalid)
            elif isinstance(event, AutopilotRebooted):
                log.warning("autopilot restarted (time_boot_ms %s -> %d): re-requesting "
                            "streams", event.last_boot_ms, event.boot_ms)
                self._request_streams(time.monotonic(), force=True)
            elif isinstance(event, AngleReanchored):
                log.info("attitude after a gap of %.0f ms: angle re-anchored at %.1f deg",
                         event.gap_ms, math.degrees(event.angle))
            elif isinstance(event, Escalated):
                e = event.escalation
                log.warning("supervisor: %s (%s: %s)", e.action.name, e.fault.value, e.detail)
        if self.machine.regime is not self._regime_sent:
            self._send_heartbeat()

    @staticmethod
    def _log_refused(event: SampleRefused) -> None:
        if event.run != 1:
            return  # the first of a run only
        if event.verdict is Verdict.INVALID:
            log.warning("non-finite or impossible attitude (roll %r, rate %r): no frame",
                        event.roll, event.rate)
        else:
            log.warning("attitude disagrees with the gyro (roll %.3f rad, rate %.3f rad/s "
                        "after %.3f rad): sample refused", event.roll, event.rate, event.angle)

    def _command_mode(self, mode: int) -> None:
        if self.sysid is None:
            return
        self.ap.mav.command_long_send(self.sysid, AUTOPILOT_COMPID, MAV_CMD_DO_SET_MODE, 0,
                                      MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0)
        log.info("asking the autopilot for mode %s", mav.mode_name(mode))

    # --- GCS commands -----------------------------------------------------------------------
    def _on_command(self, msg: Any, conn: Any, src: int, comp: int) -> None:
        if not addressed_to_us(msg, self.sysid):
            return
        command = int(msg.command)
        name = command_name(command)
        refusal = self.gate.refusal(msg, conn, src)
        if refusal is not None:
            self._ack(conn, command, MAV_RESULT_DENIED, src, comp)
            self._text(MAV_SEVERITY_WARNING, f"{name} refused: {refusal}", conn)
            return
        p1, p2, p3 = msg.param1, msg.param2, msg.param3
        decision, events = self.loop.command(command, p1, p2, p3, self._attitude_fresh())
        if decision is None:
            self._ack(conn, command, MAV_RESULT_UNSUPPORTED, src, comp)
            self._text(MAV_SEVERITY_WARNING, f"{name} refused: unsupported by the companion",
                       conn)
            return
        self._ack(conn, command, decision.result, src, comp)
        if not decision.accepted:
            self._text(MAV_SEVERITY_WARNING, refusal_text(name, decision), conn)
        else:
            log.info("%s accepted (params %s, %s, %s)", name, p1, p2, p3)
        self._act(events)

    def _attitude_fresh(self) -> bool:
        w = self._last_att_wall
        return w is not None and self.loop.invalid_run == 0 and \
            time.monotonic() - w <= self.settings.streams.stale_ms / 1000.0

    def _ack(self, conn: Any, command: int, result: int, src: int, comp: int) -> None:
        conn.mav.command_ack_send(command, result, 0, 0, src, comp)

    # --- outgoing reports -------------------------------------------------------------------
    def _text(self, severity: int, text: str, conn: Any | None = None) -> None:
        """A STATUSTEXT, rate-limited per kind and chunked when long (bimppi_link/texts.py)."""
        sent = self._texts.admit(text, time.monotonic())
        if sent is None:
            return  # counted in self._texts.suppressed (CompanionValue.TEXTS_SUPPRESSED)
        level = logging.WARNING if severity <= MAV_SEVERITY_WARNING else logging.INFO
        log.log(level, "%s", sent)
        for c in [conn] if conn is not None else self.links:
            if c.reaches_a_peer:
                self._say(c, severity, sent)
            else:
                self._unheard[c].keep(severity, sent, time.monotonic())
                self._backlogged = True

    def _say(self, link: Any, severity: int, text: str) -> None:
        self._text_id = texts.next_text_id(self._text_id)
        for chunk, text_id, seq in texts.chunks(text, self._text_id):
            link.mav.statustext_send(severity, chunk, text_id, seq)

    def _say_backlog(self, now: float) -> None:
        """What a link missed while it reached nobody, once it reaches somebody."""
        for link, backlog in self._unheard.items():
            if backlog and link.reaches_a_peer:
                missed, left_out = backlog.take(now)
                if left_out:
                    self._say(link, MAV_SEVERITY_NOTICE,
                              f"{left_out} earlier texts not kept while nobody listened")
                for severity, text in missed:
                    self._say(link, severity, text)
        self._backlogged = any(self._unheard.values())

    def _named_links(self) -> list[tuple[str, Any]]:
        return [("autopilot", self.ap)] + ([("GCS", self.gcs)] if self.gcs is not None else [])

    def input_counts(self) -> accounting.InputCounts:
        """Every link's received datagrams by outcome, summed (bimppi_link/accounting.py)."""
        total = accounting.InputCounts()
        for conn in self.links:
            total = total.add(conn.inputs)
        return total

    def _send_heartbeat(self) -> None:
        machine = self.machine
        self._regime_sent = machine.regime
        status = MAV_STATE_STANDBY
        if machine.streaming:
            status = MAV_STATE_CRITICAL if self._stale_reported else MAV_STATE_ACTIVE
        for c in self.links:
            c.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
                                 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(machine.regime), status)

    def _periodic(self, now: float) -> None:
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            # a link where we speak first (udpout, tcp, serial) gets our heartbeat at once
            if self.sysid is not None or self.ap.parsed.speaks_first:
                self._send_heartbeat()
            self._check_link(now)
        self._check_stale(now)
        if self._backlogged:
            self._say_backlog(now)
        self.jobs.poll(now)
        for command in self.payload.due(now):
            self._send_payload(command)
        heard = self.watch.last_heard
        silent = self._silence.due(now, heard)
        if silent is not None:
            log.warning("%s", waiting_for(self.ap.label, self.sysid, heard is not None, silent,
                                          self.ap.connected))
        if now >= self._next_stats:
            self._next_stats = now + 1.0
            while self._report is not None:  # the last one unfinished (1 s of no rounds)
                self._report_step()
            self._report = self._report_stats(now)
            if self.signer is not None:
                self.signer.flush()
        if self._report is not None:
            self._report_step()
        period = self.notifier.watchdog_period_s
        if period is not None and now >= self._next_watchdog:
            self._next_watchdog = now + period
            self.notifier.watchdog()

    def _check_link(self, now: float) -> None:
        silence = self.watch.lost(now)
        if silence is not None:
            self._text(MAV_SEVERITY_ERROR, f"autopilot silent for {silence:.1f} s: link lost")
            self._act(self.loop.link_lost())
        if not self.watch.up or self.sysid is None:
            return
        # A requested stream silent for check_s: ask again (lost request, autopilot restart).
        silent = self.watch.silent(now)
        if silent:
            log.info("streams %s silent: requested again", list(silent))
            self._request_streams(now, only=silent)

    def _check_stale(self, now: float) -> None:
        w = self._last_att_wall
        if w is None or self._stale_reported:
            return
        age_ms = (now - w) * 1e3  # asked before the machine: almost always fresh
        if age_ms > self.settings.streams.stale_ms and self.machine.streaming:
            self._stale_reported = True
            self.loop.stale()
            self._text(MAV_SEVERITY_WARNING, f"attitude stale {age_ms:.0f} ms: no frames, "
                                             "autopilot will HOLD")

    def _report_step(self) -> None:
        """One step of the second's report (`_report_stats`)."""
        assert self._report is not None
        if next(self._report, _REPORT_DONE) is _REPORT_DONE:
            self._report = None

    def _report_stats(self, now: float) -> Iterator[None]:
        """The second's report, one step per loop round (`_periodic` advances it): its
        figures are taken at once, at `now`, and go out over the next rounds, a few
        messages a round. In one piece it took 1.5 ms of CPU and 2.5-2.9 ms of wall time
        at 400 Hz, the longest span of the loop: a sample arriving meanwhile waited."""
        s = self.stats
        period = s.period(now - self._stats_wall)
        self._stats_wall = now
        rate, age_mean, cmp_mean = period.rate, period.age_mean, period.compute_mean
        boot = int((now - self._start_wall) * 1000) & 0xFFFFFFFF
        delay = self.loop.delay_estimator.estimate
        inputs = self.input_counts()
        values = companion_values(s, period, delay, inputs, self._texts.suppressed)
        adaptation = self.loop.adaptation
        if adaptation is not None:
            values += adaptation.named_values()
        values += progress(self.machine.job, self.tel.t)
        state = self.machine.state.value
        row = (f"{time.time():.3f},{self.tel.t:.3f},{state},{s.samples},{rate:.1f},"
               f"{s.missed},{s.frames},{age_mean:.3f},{s.age_max:.3f},"
               f"{cmp_mean:.1f},{s.compute_max:.1f},{s.bad},{s.garbage}")
        lines: list[str] = []
        if now >= self._next_stats_log and (s.samples or self.machine.streaming):
            self._next_stats_log = now + self.settings.logs.stats_log_period_s
            lines.append(
                f"loop: {state} {rate:.0f} samples/s, missed {s.missed_total}, age "
                f"{age_mean:.2f}/{s.age_max:.2f} ms, compute {cmp_mean:.0f}/"
                f"{s.compute_max:.0f} us (mean/max), frames {s.frames_total}, glitches "
                f"{s.glitches}, loop delay "
                f"{'unknown' if delay is None else f'{1000 * delay:.1f} ms'}")
            if adaptation is not None:
                lines.append(f"estimate: {adaptation.describe()}")
        if inputs.dropped_total != self._dropped_logged:
            self._dropped_logged = inputs.dropped_total
            lines.append("dropped input: " + "; ".join(
                f"{name} link {c.inputs.describe()}" for name, c in self._named_links()))
        status = f"{state} {rate:.0f} Hz frames {s.frames_total}"
        resume = self.loop.resume_state() if self.machine.streaming else None
        s.reset_period()  # the samples of the rounds to come count in the next period
        yield
        if self.sysid is not None:
            for c in self.links:
                send = c.mav.named_value_float_send
                for i, (name, value) in enumerate(values, 1):
                    send(boot, name.encode(), value)
                    if i % STATS_VALUES_PER_ROUND == 0:
                        yield
                yield
        self.logs.stats_row(row)
        for line in lines:
            log.info("%s", line)
        self.notifier.status(status)
        yield
        if resume is not None:
            self._write_state_file(resume)
            yield
        self.logs.flush()

    # --- resume state -----------------------------------------------------------------------
    def _write_state_file(self, state: ResumeState) -> None:
        """The state as of now, written by the disk writer (after any earlier one)."""
        path = self.state_file
        if path is not None:
            wall = time.time()
            self.disk.submit(lambda: resume_file.write(path, state, wall), "state file")
