"""The ground station's picture of the vehicle: a pure model fed MAVLink messages with the
time they arrived, and a pure formatter that turns it into the lines of the status screen.

The model never reads a clock or a socket: the shell passes `now` in, so the tests can feed
it any sequence of messages, including garbage, and check what the operator would see.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from ..accounting import InputCounts, from_named_values
from ..identify import PARAMETERS
from ..protocol import (
    ACTUATOR_GROUP,
    AUTOPILOT_COMPID,
    COMPANION_COMPID,
    CONTROL_SLOT_PHI,
    CONTROL_SLOT_PHI_REF,
    CONTROL_SLOT_TORQUE,
    ECHO_SLOT_AGE_MS,
    JOB_TEXT_PREFIX,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MODE_NAMES,
    MOTOR_COUNT,
    NV_AUTOPILOT_PREFIX,
    NV_COMPANION_PREFIX,
    NV_COMPUTE,
    NV_COMPUTE_MAX,
    NV_FRAMES,
    NV_FRAMES_ACCEPTED,
    NV_LOOP_RATE,
    NV_MISSED,
    NV_REFERENCE,
    NV_ROLL,
    NV_SAMPLE_AGE,
    NV_SAMPLE_AGE_MAX,
    NV_TORQUE,
    RC_CHANNEL_THROTTLE,
    TEXT_STREAM_LOST,
    CompanionValue,
    EchoState,
    EstimateValue,
    JobState,
    Regime,
    hold_pwm,
    regime_of_mode,
    throttle_fraction,
)
from .commands import Text, TextAssembler

RATE_WINDOW_S = 3.0
TEXT_HISTORY = 6

# Past this age (s) a value is shown STALE, by the message type that carried it: a few
# periods of the rate it normally comes at (HEARTBEAT and the 1 Hz counters 1 Hz,
# RC_CHANNELS / SERVO_OUTPUT_RAW / echo 10 Hz, ATTITUDE and the stream faster).
STALE_AFTER_S = {
    "HEARTBEAT": 3.0,
    "ATTITUDE": 1.0,
    "SET_ACTUATOR_CONTROL_TARGET": 1.0,
    "RC_CHANNELS": 1.5,
    "SERVO_OUTPUT_RAW": 1.5,
    "ACTUATOR_CONTROL_TARGET": 1.5,
    "NAMED_VALUE_FLOAT": 3.0,
    "NAMED_VALUE_INT": 3.0,
}
STALE_DEFAULT_S = 3.0
# The shown fields, each stamped (Status.updated) with when and by what it was last set.
FIELDS = ("ap_hb", "companion_hb", "roll", "phi", "phi_ref", "torque", "rc", "pwm", "echo",
          "companion_values", "ap_counters")

# NAMED_VALUE_FLOAT names the companion sends once a second (`bimppi link`): loop rate,
# sample age mean/max (ms), compute time mean/max (us), missed samples, frames sent.
# LNK_PHI / LNK_REF / LNK_TAU (rad, rad, N m) are read when the companion sends them.
# Anything else is shown under "companion values" as it comes.
NVF_PHI = (NV_ROLL.lower(), "phi")
NVF_PHI_REF = (NV_REFERENCE.lower(), "phi_ref")
NVF_TORQUE = (NV_TORQUE.lower(), "torque")
# NAMED_VALUE_INT from the autopilot (the SITL vehicle; patched firmware if it has them):
# ACT_OK accepted frames, ACT_<reason> frames dropped for each FrameRejection reason.
NVI_ACCEPTED = NV_FRAMES_ACCEPTED
NVI_REJECTED_PREFIX = NV_AUTOPILOT_PREFIX



def mode_name(custom_mode: int | None) -> str:
    if custom_mode is None:
        return "?"
    return MODE_NAMES.get(custom_mode, f"mode {custom_mode}")


def companion_state_name(custom_mode: int | None) -> str:
    if custom_mode is None:
        return "?"
    try:
        return Regime(custom_mode).name
    except ValueError:
        return f"state {custom_mode}"


def unwrap(previous: float | None, wrapped: float) -> float:
    """Continue `previous` (unwrapped, rad) with a new angle that wraps at +-pi."""
    if previous is None or not math.isfinite(previous):
        return wrapped
    return previous + math.remainder(wrapped - previous, 2 * math.pi)


def _finite(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _clean_text(raw: Any) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).decode("utf-8", "replace")
    return str(raw).split("\x00", 1)[0].strip()


@dataclass
class Status:
    """Everything the status screen shows. Units: rad, ms, s; None = not seen yet."""

    sysid: int | None = None
    ap_mode: int | None = None
    ap_armed: bool | None = None
    ap_last_hb: float | None = None
    companion_state: int | None = None
    companion_last_hb: float | None = None
    roll: float | None = None  # autopilot ATTITUDE, unwrapped here
    phi: float | None = None  # the companion's unwrapped roll (its stream / values)
    phi_ref: float | None = None
    torque: float | None = None
    rc_throttle: int | None = None
    pwm: list[int | None] = field(default_factory=lambda: [None] * MOTOR_COUNT)
    echo_state: int | None = None
    echo_age_ms: float | None = None
    echo_time_usec: int | None = None
    frames_seen: int = 0  # SET_ACTUATOR_CONTROL_TARGET frames the GCS saw (if routed)
    dropped: int | None = None  # frames the autopilot dropped (NAMED_VALUE_INT ACT_*)
    rejections: dict[str, int] = field(default_factory=dict)
    accepted_frames: int | None = None
    ap_values: dict[str, int] = field(default_factory=dict)  # every NAMED_VALUE_INT
    stream_lost_events: int = 0
    values: dict[str, float] = field(default_factory=dict)  # every NAMED_VALUE_FLOAT
    texts: deque[Text] = field(default_factory=lambda: deque(maxlen=TEXT_HISTORY))
    arrivals: dict[str, deque[float]] = field(default_factory=dict)
    garbage: int = 0  # messages the model could not use (bad fields)
    gcs_inputs: InputCounts | None = None  # this ground station's own, set by its shell
    # field (FIELDS) -> (arrival time, message type) of the message that last set it
    updated: dict[str, tuple[float, str]] = field(default_factory=dict)


@dataclass(frozen=True)
class Freshness:
    """How old a shown value is, and whether that is past its message type's limit."""

    age_s: float
    stale: bool

    def tag(self) -> str:
        return f"STALE {self.age_s:.1f} s" if self.stale else f"{self.age_s:.1f} s"


def freshness(st: Status, name: str, now: float) -> Freshness | None:
    """The age of field `name` (FIELDS) at `now`; None if it was never set."""
    seen = st.updated.get(name)
    if seen is None:
        return None
    t, kind = seen
    age = max(0.0, now - t)
    return Freshness(age, age > STALE_AFTER_S.get(kind, STALE_DEFAULT_S))


def age_tag(st: Status, name: str, now: float, never: str = "never") -> str:
    f = freshness(st, name, now)
    return never if f is None else f.tag()


def roll_field(st: Status) -> str:
    """Which field the shown roll is: the companion's unwrapped phi when it sends one."""
    return "phi" if st.phi is not None else "roll"


class StatusModel:
    """Feed it every received message with its arrival time; read `status`."""

    def __init__(self, sysid: int | None = None) -> None:
        self.status = Status(sysid=sysid)
        self.assembler = TextAssembler()
        self._kind = ""  # the type of the message being handled (for Status.updated)

    # -- input -----------------------------------------------------------------------------
    def feed(self, msg: Any, now: float) -> None:
        try:
            kind = msg.get_type()
            src_sys = msg.get_srcSystem()
            src_comp = msg.get_srcComponent()
        except AttributeError:
            self.status.garbage += 1
            return
        if kind == "BAD_DATA":
            self.status.garbage += 1
            return
        st = self.status
        if st.sysid is not None and src_sys != st.sysid:
            return  # another vehicle on the same link
        key = f"{'AP' if src_comp == AUTOPILOT_COMPID else src_comp}:{kind}"
        st.arrivals.setdefault(key, deque()).append(now)
        self._trim(now)
        try:
            handler = getattr(self, f"_on_{kind.lower()}", None)
            if handler is not None:
                self._kind = kind
                handler(msg, src_sys, src_comp, now)
        except (AttributeError, TypeError, ValueError, IndexError):
            st.garbage += 1

    def _stamp(self, name: str, now: float) -> None:
        self.status.updated[name] = (now, self._kind)

    def _trim(self, now: float) -> None:
        for q in self.status.arrivals.values():
            while q and q[0] < now - RATE_WINDOW_S:
                q.popleft()

    def _on_heartbeat(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        st = self.status
        if src_comp == AUTOPILOT_COMPID:
            if st.sysid is None:
                st.sysid = src_sys
            st.ap_mode = int(msg.custom_mode)
            st.ap_armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            st.ap_last_hb = now
            self._stamp("ap_hb", now)
        elif src_comp == COMPANION_COMPID:
            if st.sysid is None:
                st.sysid = src_sys
            st.companion_state = int(msg.custom_mode)
            st.companion_last_hb = now
            self._stamp("companion_hb", now)

    def _on_attitude(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        if src_comp != AUTOPILOT_COMPID:
            return
        roll = _finite(msg.roll)
        if roll is not None:
            self.status.roll = unwrap(self.status.roll, roll)
            self._stamp("roll", now)

    def _on_rc_channels(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        value = getattr(msg, f"chan{RC_CHANNEL_THROTTLE}_raw")
        self.status.rc_throttle = int(value) if value not in (0, 65535) else None
        self._stamp("rc", now)

    def _on_servo_output_raw(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        if src_comp != AUTOPILOT_COMPID:
            return
        self.status.pwm = [int(getattr(msg, f"servo{i + 1}_raw")) for i in range(MOTOR_COUNT)]
        self._stamp("pwm", now)

    def _on_actuator_control_target(self, msg: Any, src_sys: int, src_comp: int,
                                    now: float) -> None:
        if src_comp != AUTOPILOT_COMPID:
            return
        st = self.status
        st.echo_state = int(msg.group_mlx)
        st.echo_age_ms = _finite(msg.controls[ECHO_SLOT_AGE_MS])
        st.echo_time_usec = int(msg.time_usec)
        self._stamp("echo", now)

    def _on_set_actuator_control_target(self, msg: Any, src_sys: int, src_comp: int,
                                        now: float) -> None:
        # Only visible if the router forwards the companion's stream to the GCS.
        if src_comp != COMPANION_COMPID or msg.group_mlx != ACTUATOR_GROUP:
            return
        st = self.status
        st.frames_seen += 1
        st.phi_ref = _finite(msg.controls[CONTROL_SLOT_PHI_REF])
        st.phi = _finite(msg.controls[CONTROL_SLOT_PHI])
        st.torque = _finite(msg.controls[CONTROL_SLOT_TORQUE])
        for name in ("phi_ref", "phi", "torque"):
            self._stamp(name, now)

    def _on_named_value_float(self, msg: Any, src_sys: int, src_comp: int,
                              now: float) -> None:
        if src_comp != COMPANION_COMPID:
            return
        name = _clean_text(msg.name)
        value = _finite(msg.value)
        if not name or value is None:
            self.status.garbage += 1
            return
        st = self.status
        st.values[name] = value
        self._stamp("companion_values", now)
        low = name.lower()
        if low in NVF_PHI:
            st.phi = value
            self._stamp("phi", now)
        elif low in NVF_PHI_REF:
            st.phi_ref = value
            self._stamp("phi_ref", now)
        elif low in NVF_TORQUE:
            st.torque = value
            self._stamp("torque", now)

    def _on_named_value_int(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        if src_comp != AUTOPILOT_COMPID:
            return
        name = _clean_text(msg.name)
        if not name:
            self.status.garbage += 1
            return
        st = self.status
        st.ap_values[name] = int(msg.value)
        self._stamp("ap_counters", now)
        if name == NVI_ACCEPTED:
            st.accepted_frames = int(msg.value)
        elif name.startswith(NVI_REJECTED_PREFIX):
            st.rejections[name[len(NVI_REJECTED_PREFIX):].lower()] = int(msg.value)
            st.dropped = sum(st.rejections.values())

    def _on_statustext(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        text = self.assembler.push_msg(msg)
        if not text:
            return
        self.status.texts.append(Text(now, src_comp, int(msg.severity), text))
        if src_comp == AUTOPILOT_COMPID and text.startswith(TEXT_STREAM_LOST):
            self.status.stream_lost_events += 1

    # -- derived ---------------------------------------------------------------------------
    def rate(self, key: str, now: float | None = None) -> float:
        """Arrivals per second over the last RATE_WINDOW_S (before `now`, if given: a
        silent source's rate falls to 0 instead of keeping its last value)."""
        q = self.status.arrivals.get(key)
        times = list(q or ()) if now is None else [t for t in q or () if t >= now - RATE_WINDOW_S]
        if len(times) < 2:
            return 0.0
        span = times[-1] - times[0]
        return (len(times) - 1) / span if span > 0 else 0.0

    def rates(self, now: float | None = None) -> dict[str, float]:
        return {k: self.rate(k, now) for k in sorted(self.status.arrivals)}


# --- formatting -----------------------------------------------------------------------------
def _deg(rad: float | None, width: int = 8) -> str:
    return f"{math.degrees(rad):{width}.1f}°" if rad is not None else " " * (width - 1) + "?°"


def _age(last: float | None, now: float) -> str:
    """A text's age (texts are events, never stale)."""
    return "never" if last is None else f"{now - last:.1f} s ago"


def _stamp_of(st: Status, name: str, now: float) -> str:
    """` (0.3 s)` / ` (STALE 11.2 s)` after a value; nothing if it was never set."""
    f = freshness(st, name, now)
    return "" if f is None else f" ({f.tag()})"


def _source(compid: int) -> str:
    return {AUTOPILOT_COMPID: "AP", COMPANION_COMPID: "companion"}.get(compid, f"c{compid}")


def format_status(model: StatusModel, now: float) -> list[str]:
    """The status screen as plain lines (no colour, no cursor codes)."""
    st = model.status
    armed = {None: "?", True: "ARMED", False: "disarmed"}[st.ap_armed]
    regime = "" if st.ap_mode is None else f" ({regime_of_mode(st.ap_mode).name})"
    lines = [
        f"BiMPPI  sysid {st.sysid if st.sysid is not None else '?'}   (ages: since the "
        "value last came; STALE past its message's limit)",
        f"autopilot  {mode_name(st.ap_mode)}{regime}  {armed}"
        f"   heartbeat {age_tag(st, 'ap_hb', now)}",
        f"companion  {companion_state_name(st.companion_state)}"
        f"   heartbeat {age_tag(st, 'companion_hb', now)}",
    ]
    job = job_line(st)
    if job is not None:
        lines.append(job + _stamp_of(st, "companion_values", now))
    roll = st.phi if st.phi is not None else st.roll
    error = roll - st.phi_ref if roll is not None and st.phi_ref is not None else None
    lines.append(f"roll {_deg(roll)}{_stamp_of(st, roll_field(st), now)}"
                 f"   ref {_deg(st.phi_ref)}{_stamp_of(st, 'phi_ref', now)}"
                 f"   error {_deg(error)}"
                 + (f"   torque {st.torque:6.3f} N·m{_stamp_of(st, 'torque', now)}"
                    if st.torque is not None else ""))
    if st.rc_throttle is not None:
        frac = throttle_fraction(st.rc_throttle)
        lines.append(f"collective  RC{RC_CHANNEL_THROTTLE} {st.rc_throttle}  {frac * 100:5.1f} %"
                     f"  (HOLD PWM {hold_pwm(st.rc_throttle)}){_stamp_of(st, 'rc', now)}")
    else:
        lines.append("collective  ?" + _stamp_of(st, "rc", now))
    lines.append("PWM  " + "  ".join(f"out{i + 1} {p if p is not None else '?':>4}"
                                     for i, p in enumerate(st.pwm))
                 + _stamp_of(st, "pwm", now))
    if st.echo_state is not None:
        try:
            echo = EchoState(st.echo_state).name
        except ValueError:
            echo = f"group {st.echo_state}"
        age = f"{st.echo_age_ms:.0f} ms" if st.echo_age_ms is not None else "?"
        lines.append(f"stream  {echo}   frame age {age}{_stamp_of(st, 'echo', now)}")
    else:
        lines.append("stream  ? (no ACTUATOR_CONTROL_TARGET echo yet)")
    v = st.values
    if NV_LOOP_RATE in v:
        lines.append(
            f"companion loop {v[NV_LOOP_RATE]:.0f} Hz   sample age "
            f"{v.get(NV_SAMPLE_AGE, math.nan):.1f}/{v.get(NV_SAMPLE_AGE_MAX, math.nan):.1f} ms"
            f"   compute {v.get(NV_COMPUTE, math.nan):.0f}"
            f"/{v.get(NV_COMPUTE_MAX, math.nan):.0f} us (mean/max)   missed "
            f"{v.get(NV_MISSED, math.nan):.0f}   frames sent {v.get(NV_FRAMES, math.nan):.0f}"
            + _stamp_of(st, "companion_values", now))
    if EstimateValue.MGR in v:
        lines.append(estimate_line(v) + _stamp_of(st, "companion_values", now))
    if st.dropped is not None:
        why = ", ".join(f"{k} {n}" for k, n in sorted(st.rejections.items()) if n)
        ok = f"accepted {st.accepted_frames}   " if st.accepted_frames is not None else ""
        lines.append(f"autopilot frames {ok}dropped {st.dropped}" + (f" ({why})" if why else "")
                     + _stamp_of(st, "ap_counters", now))
    else:
        lines.append("autopilot frames dropped ? (no counters from the autopilot)")
    lines.append(f"stream-lost events {st.stream_lost_events}   unusable messages {st.garbage}")
    lines.append(dropped_input_line(st))
    shown = [f"{k} {r:.0f}/s" for k, r in model.rates(now).items() if r > 0]
    lines.append("rates")
    for i in range(0, len(shown), 4):
        lines.append("  " + "  ".join(shown[i:i + 4]))
    if not shown:
        lines.append("  none")
    shown_values = {k: x for k, x in v.items() if not k.startswith(NV_COMPANION_PREFIX)}
    if shown_values:
        lines.append("companion values  " + "  ".join(f"{k}={x:.4g}"
                                                      for k, x in sorted(shown_values.items()))
                     + _stamp_of(st, "companion_values", now))
    lines.append("messages:")
    lines.extend(f"  {_age(t.t, now):>10}  {_source(t.compid):>9}  {t.text}"
                 for t in st.texts)
    return lines


def job_state(st: Status) -> JobState | None:
    """The companion's job state from its values; None: it has not sent one."""
    value = st.values.get(CompanionValue.JOB_STATE)
    if value is None:
        return None
    try:
        return JobState(round(value))
    except ValueError:
        return None


def last_job_text(st: Status) -> Text | None:
    """The companion's latest `JOB: ...` report (a stop, the end of the job)."""
    for t in reversed(st.texts):
        if t.compid == COMPANION_COMPID and t.text.startswith(JOB_TEXT_PREFIX):
            return t
    return None


def job_line(st: Status) -> str | None:
    """`job RUNNING  stops 3/12  covered 60°  (last: JOB: stop 3/12 ...)`, or None when no
    job is loaded (or the companion reports no job state)."""
    state = job_state(st)
    if state is None or state is JobState.NONE:
        return None
    v = st.values

    def count(name: str) -> str:
        return f"{v[name]:.0f}" if name in v else "?"

    cov = CompanionValue.JOB_COVERED
    covered = f"{v[cov]:.0f}°" if cov in v else "?°"
    last = last_job_text(st)
    done, stops = count(CompanionValue.JOB_DONE), count(CompanionValue.JOB_STOPS)
    return (f"job  {state.name}  stops {done}/{stops}  "
            f"covered {covered}" + (f"  (last: {last.text})" if last is not None else ""))


def job_lines(st: Status) -> list[str]:
    """`bimppi gcs job status`: the job line and every job report heard."""
    line = job_line(st)
    if line is None:
        line = "job  none loaded" if job_state(st) is JobState.NONE else \
            "job  ? (no job state heard from the companion: not yet, or it flies no jobs)"
    reports = [t.text for t in st.texts
               if t.compid == COMPANION_COMPID and t.text.startswith(JOB_TEXT_PREFIX)]
    return [line, *(f"  {r}" for r in reports)]


def estimate_line(values: dict[str, float]) -> str:
    """The companion's on-line identification (adaptation.py), from its NAMED_VALUE_FLOATs:
    the parameters flown with, which are trusted, and which law that gives."""
    v = values
    nan = math.nan
    bits = v.get(EstimateValue.TRUSTED, nan)
    bits = int(bits) if math.isfinite(bits) else 0
    trusted = ",".join(n for i, n in enumerate(PARAMETERS) if bits >> i & 1) or "none"
    gravity = v.get(EstimateValue.GRAVITY)
    law = {1.0: "gravity cancelled", 0.0: "configured law"}.get(gravity, "law ?")  # type: ignore[arg-type]
    return (f"estimate  m g r {v.get(EstimateValue.MGR, nan):.3f} N·m   CoM offset "
            f"{v.get(EstimateValue.COM, nan):+.1f}°   friction arm "
            f"{1000 * v.get(EstimateValue.FRICTION, nan):.1f} mm   viscous "
            f"{v.get(EstimateValue.VISCOUS, nan):.3f} N·m·s/rad   trusted {trusted}   "
            f"{law}   samples {v.get(EstimateValue.SAMPLES, nan):.0f} "
            f"(refused {v.get(EstimateValue.REJECTED, nan):.0f})")


def _drops(counts: dict[str, int] | None) -> str:
    if not counts:
        return "?"
    why = ", ".join(f"{r} {n}" for r, n in counts.items() if n)
    return f"{sum(counts.values())}" + (f" ({why})" if why else "")


def dropped_input_line(st: Status) -> str:
    """Datagrams each endpoint dropped, by reason: the companion's input-drop values, the
    autopilot's MAV_D* counters, and this ground station's own."""
    own = None if st.gcs_inputs is None else st.gcs_inputs.dropped
    return (f"dropped input  companion {_drops(from_named_values(st.values, NV_COMPANION_PREFIX))}"
            f"   autopilot {_drops(from_named_values(st.ap_values, 'MAV_'))}"
            f"   ground station {_drops(own)}")


# What the one-line views name when it is stale: (field, word)
LINE_FIELDS = (("ap_hb", "autopilot"), ("companion_hb", "companion"), ("roll", "attitude"),
               ("phi", "phi"), ("phi_ref", "ref"), ("pwm", "pwm"), ("echo", "stream"))


def stale_summary(st: Status, now: float) -> str:
    """` STALE autopilot 11.2 s, attitude 11.2 s` for what is stale, else ``."""
    stale = []
    for name, word in LINE_FIELDS:
        f = freshness(st, name, now)
        if f is not None and f.stale:
            stale.append(f"{word} {f.age_s:.1f} s")
    return " STALE " + ", ".join(stale) if stale else ""


def status_line(model: StatusModel, now: float) -> str:
    """One line for MAVProxy's console / a compact terminal."""
    st = model.status
    roll = st.phi if st.phi is not None else st.roll
    error = roll - st.phi_ref if roll is not None and st.phi_ref is not None else None
    pwm = "/".join(str(p) if p is not None else "?" for p in st.pwm)
    echo = "?"
    if st.echo_state is not None:
        echo = {0: "off", 1: "ACTIVE", 2: "HOLD"}.get(st.echo_state, str(st.echo_state))
    state = job_state(st)
    job = "" if state is None or state is JobState.NONE else \
        f" job {state.name} {st.values.get(CompanionValue.JOB_DONE, math.nan):.0f}/" \
        f"{st.values.get(CompanionValue.JOB_STOPS, math.nan):.0f}"
    return (f"BiMPPI {mode_name(st.ap_mode)} node:{companion_state_name(st.companion_state)} "
            f"roll {_deg(roll, 1).strip()} ref {_deg(st.phi_ref, 1).strip()} "
            f"err {_deg(error, 1).strip()} pwm {pwm} stream {echo}{job}"
            + stale_summary(st, now))


def texts_from(items: Iterable[Text], compid: int) -> list[Text]:
    return [t for t in items if t.compid == compid]
