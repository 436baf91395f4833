"""The autopilot side of the actuator stream (contract: "Actuator stream", "Timeouts and
fallback"): frame validation with one counter per rejection reason, the INSPECT entry rule,
HOLD on stream loss and the resume after consecutive fresh frames.

Pure: every method takes the simulated time in microseconds; nothing here reads a clock or
a socket, so the logic is unit-tested directly and behaves the same under --speedup.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    AUTOPILOT_COMPID,
    AUTOPILOT_CONTRACT_VERSION,
    COMPANION_COMPID,
    ECHO_SLOT_AGE_MS,
    ECHO_SLOT_CONTRACT,
    ECHO_SLOT_DROPS,
    ECHO_SLOT_LAST_REJECTION,
    ENTRY_FRAMES,
    ENTRY_WINDOW_MS,
    MOTOR_COUNT,
    REJECTION_TEXT_PERIOD_S,
    RESUME_FRAMES,
    STREAM_CLOCK_RESET_S,
    TEXT_DROPPED_FORMAT,
    TEXT_DROPPED_SOURCE_FORMAT,
    TEXT_STREAM_LOST,
    TEXT_STREAM_RESUMED,
    EchoState,
    FrameRejection,
    control_from_pwm,
    pwm_from_control,
)

# The five counted in TEXT_DROPPED_FORMAT (the contract's v1 line); SOURCE has its own line.
TEXT_DROPPED_REASONS = tuple(r for r in FrameRejection if r is not FrameRejection.SOURCE)


def validate_frame(sysid: int, target_system: int, target_component: int, group_mlx: int,
                   time_usec: float, controls: Sequence[float],
                   last_time_usec: int | None, source: tuple[int, int] | None = None,
                   companion: tuple[int, int] | None = None) -> FrameRejection | None:
    """Why a SET_ACTUATOR_CONTROL_TARGET must be dropped, or None if it is valid.

    Checked in the contract's order: target, source (the sender must be the configured
    companion `companion`, default (sysid, 191); `source` None = not known, not checked),
    group, finiteness (controls and time), range of controls[0..3], then time_usec strictly
    above the last accepted frame's.
    """
    if target_system != sysid or target_component != AUTOPILOT_COMPID:
        return FrameRejection.TARGET
    if source is not None and tuple(source) != (companion or (sysid, COMPANION_COMPID)):
        return FrameRejection.SOURCE
    if group_mlx != ACTUATOR_GROUP:
        return FrameRejection.GROUP
    try:
        values = [float(c) for c in controls]
        t = float(time_usec)
    except (TypeError, ValueError):
        return FrameRejection.NOT_FINITE
    if len(values) < MOTOR_COUNT or not all(math.isfinite(v) for v in values) \
            or not math.isfinite(t):
        return FrameRejection.NOT_FINITE
    for v in values[:MOTOR_COUNT]:
        if not -1.0 <= v <= 1.0:
            return FrameRejection.OUT_OF_RANGE
    if last_time_usec is not None and t <= last_time_usec:
        return FrameRejection.TIME_NOT_INCREASING
    return None


@dataclass
class StreamCounters:
    accepted: int = 0
    rejected: dict[FrameRejection, int] = field(
        default_factory=lambda: {r: 0 for r in FrameRejection})
    garbage: int = 0  # undecodable datagrams, bad CRC, unknown ids on any link
    holds: int = 0
    resumes: int = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class ActuatorStream:
    """Validation, entry rule, HOLD and resume, on simulated time."""

    def __init__(self, sysid: int, timeout_ms: int,
                 reset_s: float = STREAM_CLOCK_RESET_S,
                 companion: tuple[int, int] | None = None) -> None:
        self.sysid = sysid
        self.companion = companion or (sysid, COMPANION_COMPID)
        self.last_source: tuple[int, int] | None = None  # sender of the last SOURCE drop
        self._reported_source = 0
        self.timeout_us = timeout_ms * 1000
        self.reset_us = round(reset_s * 1e6)
        self.window_us = ENTRY_WINDOW_MS * 1000
        self.counters = StreamCounters()
        self.state = EchoState.NOT_INSPECTING
        self.last_time_usec: int | None = None  # the last accepted frame's own clock
        self.last_valid_us: int | None = None  # when (our time) it arrived
        self.controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.extra: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)  # controls[4..7], logged only
        self._recent: deque[int] = deque(maxlen=64)  # arrival times of valid frames
        self._fresh = 0  # consecutive fresh frames while in HOLD
        self._reported_rejections = 0
        self.last_rejection: FrameRejection | None = None
        self._last_report_us: int | None = None

    # --- frames -------------------------------------------------------------------------
    def offer(self, t_us: int, target_system: int, target_component: int, group_mlx: int,
              time_usec: float, controls: Sequence[float],
              source: tuple[int, int] | None = None) -> FrameRejection | None:
        """A received frame from `source` (sysid, compid); returns the rejection reason or
        None (accepted)."""
        if self.last_valid_us is not None and t_us - self.last_valid_us > self.reset_us:
            self.last_time_usec = None  # a long-silent link: forget its clock (as the firmware)
        reason = validate_frame(self.sysid, target_system, target_component, group_mlx,
                                time_usec, controls, self.last_time_usec, source,
                                self.companion)
        if reason is FrameRejection.SOURCE:
            self.last_source = source
        if reason is not None:
            self.counters.rejected[reason] += 1
            self.last_rejection = reason
            self._fresh = 0
            return reason
        self.counters.accepted += 1
        fresh = self.last_valid_us is not None and t_us - self.last_valid_us <= self.timeout_us
        self.last_time_usec = int(time_usec)
        self.last_valid_us = t_us
        values = [float(c) for c in controls]
        self.controls = (values[0], values[1], values[2], values[3])
        self.extra = tuple(values[4:8])
        self._recent.append(t_us)
        if self.state == EchoState.HOLD:
            self._fresh = self._fresh + 1 if fresh else 1
        return None

    def frames_in_window(self, t_us: int) -> int:
        return sum(1 for t in self._recent if t_us - t <= self.window_us)

    def can_enter(self, t_us: int) -> bool:
        return self.frames_in_window(t_us) >= ENTRY_FRAMES

    # --- inspection state ---------------------------------------------------------------
    def enter(self) -> None:
        self.state = EchoState.ACTIVE
        self._fresh = 0

    def leave(self) -> None:
        self.state = EchoState.NOT_INSPECTING
        self._fresh = 0

    def update(self, t_us: int) -> str | None:
        """Advance HOLD/resume at time t_us; returns a STATUSTEXT to send, if any."""
        if self.state == EchoState.ACTIVE:
            if self.last_valid_us is None or t_us - self.last_valid_us > self.timeout_us:
                self.state = EchoState.HOLD
                self._fresh = 0
                self.counters.holds += 1
                return TEXT_STREAM_LOST
        elif self.state == EchoState.HOLD and self._fresh >= RESUME_FRAMES \
                and self.last_valid_us is not None \
                and t_us - self.last_valid_us <= self.timeout_us:
            self.state = EchoState.ACTIVE
            self._fresh = 0
            self.counters.resumes += 1
            return TEXT_STREAM_RESUMED
        return None

    def rejection_report(self, t_us: int) -> str | None:
        """At most once a second: a STATUSTEXT about frames dropped since the last one."""
        if self.last_rejection is None:
            return None  # none dropped yet (offer counts each drop and sets this with it)
        total = self.counters.rejected_total
        if total == self._reported_rejections:
            return None
        period = round(REJECTION_TEXT_PERIOD_S * 1e6)
        if self._last_report_us is not None and t_us - self._last_report_us < period:
            return None
        self._reported_rejections = total
        self._last_report_us = t_us
        text = TEXT_DROPPED_FORMAT.format(*(self.counters.rejected[r]
                                            for r in TEXT_DROPPED_REASONS))
        n_source = self.counters.rejected[FrameRejection.SOURCE]
        if n_source != self._reported_source:
            # as the firmware: a second line, naming the last sender
            self._reported_source = n_source
            src = self.last_source or (0, 0)
            text += "\n" + TEXT_DROPPED_SOURCE_FORMAT.format(n_source, src[0], src[1])
        return text

    def age_ms(self, t_us: int) -> float:
        """ms since the last valid frame (-1 if none yet): the echo's controls[4]."""
        if self.last_valid_us is None:
            return -1.0
        return (t_us - self.last_valid_us) / 1000.0

    def echo(self, t_us: int, inspecting: bool, armed: bool,
             outputs: Sequence[int]) -> tuple[int, int, list[float]]:
        """The ACTUATOR_CONTROL_TARGET echo as (time_usec, group_mlx, controls): the
        stream's state (0 outside INSPECT), the values applied (the streamed controls while
        ACTIVE and armed, else the outputs' PWM as controls), then the echo slots."""
        state = self.state if inspecting else EchoState.NOT_INSPECTING
        if state == EchoState.ACTIVE and armed:
            applied = list(self.controls)
        else:
            applied = [control_from_pwm(p) for p in outputs[:MOTOR_COUNT]]
        controls = [*applied, 0.0, 0.0, 0.0, 0.0]
        controls[ECHO_SLOT_AGE_MS] = self.age_ms(t_us)
        controls[ECHO_SLOT_DROPS] = float(self.counters.rejected_total)
        controls[ECHO_SLOT_LAST_REJECTION] = (-1.0 if self.last_rejection is None
                                              else float(self.last_rejection))
        controls[ECHO_SLOT_CONTRACT] = float(AUTOPILOT_CONTRACT_VERSION)
        return self.last_time_usec or 0, int(state), controls

    def active_pwm(self) -> tuple[int, int, int, int]:
        c = self.controls
        return (pwm_from_control(c[0]), pwm_from_control(c[1]), pwm_from_control(c[2]),
                pwm_from_control(c[3]))
