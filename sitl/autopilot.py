"""The emulated patched ArduCopter: modes, arming, RC, the N/R flight controllers, the
INSPECT stream -> PWM path and HOLD. Pure: the MAVLink shell calls it with simulated time
and forwards what it reports (`texts`, `mode_changed`).

Mode behaviour (contract "Operating modes"):
- N (STABILIZE, ALT_HOLD, GUIDED, LOITER, LAND): cascaded PID, roll equilibrium 0, motor
  forces 0..+fmax -> PWM 1500..2000;
- REVERSE (50): stabilize with roll target pilot roll + 180 deg, no angle boost, forces
  -fmax..0 -> PWM 1000..1500;
- INSPECT (51): PWM_i = round(1500 + 500 controls[i]) from the companion's stream on outputs
  1..4; stream lost -> HOLD (contract v3): the attitude controller holds the attitude at the
  loss, the collective is the last frame's push toward the pipe (at least INSP_PUSH), the
  mixer in R (forces -fmax..0), as the firmware's stock mixer with reversed thrust.
Disarmed, every output is 1500.

Failsafes (radio, GCS loss, battery; when the last two fire: sitl/failsafes.py) respond as
ArduCopter's events.cpp with patch 0005: landed (or in the arming delay) disarms, except in
INSPECT, where "landed" means pressed onto the pipe; REVERSE and INSPECT then continue;
the stock modes take the configured action, LAND for every return or brake action (the
SITL has no RTL, SmartRTL or BRAKE: the firmware's own fallback when RTL cannot start).
"""

from __future__ import annotations

import math
from dataclasses import replace

from bimppi_link.mixer import Mixer
from bimppi_link.protocol import (
    ARMING_DELAY_S,
    ENTRY_FRAMES,
    ENTRY_WINDOW_MS,
    HOLD_TEXT_PERIOD_S,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MODE_NAMES,
    PWM_NEUTRAL,
    RC_CHANNEL_MODE,
    RC_CHANNEL_PITCH,
    RC_CHANNEL_ROLL,
    RC_CHANNEL_THROTTLE,
    RC_CHANNEL_YAW,
    RC_PWM_MIN,
    TEXT_HOLD_FORMAT,
    CopterMode,
    EchoState,
    Regime,
    control_from_pwm,
    pwm_from_control,
    pwm_is_valid,
    regime_of_mode,
    throttle_fraction,
)
from bimppi_link.pwm import ThrustCurve
from bimppi_link.vehicle import Allocation

from .config import Resolved
from .control import AttitudeController, PositionController, attitude_from_force
from .estimator import Estimate
from .failsafes import (
    LAND_PRIORITY,
    BatteryEvent,
    BatteryMonitor,
    FailsafeAction,
    FailsafeOption,
    FailsafeSettings,
    GcsEvent,
    GcsWatch,
    battery_arming_failure,
    gcs_action,
)
from .physics import quat_from_euler_flu
from .stream import ActuatorStream

NEUTRAL4 = (PWM_NEUTRAL,) * 4
RC_COUNT = 18
FORCE_DISARM_MAGIC = 21196
LAND_DETECT_S = 1.0
ATC_RAT_RLL_IMAX = 0.5  # ArduCopter default: the rate integrator's share of the roll command
HOLD_ROLL_COMMAND = 0.5  # AP_MotorsMatrix X quad: a full roll command is +-0.5 per motor
# FS_THR_ENABLE 3 as bimppi.parm sets it: the radio failsafe's action
RADIO_FAILSAFE_ACTION = FailsafeAction.LAND
# ArduCopter runs failsafe_gcs_check at 3 Hz and the battery monitor (its failsafes) at 10 Hz
GCS_CHECK_PERIOD_US = 333_333
BATTERY_CHECK_PERIOD_US = 100_000
# what the SITL does for them: LAND (an unknown action does nothing, as the firmware's switch)
LANDING_ACTIONS = frozenset(FailsafeAction) - {FailsafeAction.NONE, FailsafeAction.TERMINATE}
# Mode::is_autopilot(): the stock modes the pilot does not fly
AUTOPILOT_MODES = (CopterMode.GUIDED, CopterMode.LAND)


def mode_name(mode: int) -> str:
    return MODE_NAMES.get(mode, str(mode))


def _stick(pwm: int) -> float:
    """RC roll/pitch/yaw stick in [-1, 1] with a small deadzone."""
    v = control_from_pwm(pwm)
    if abs(v) < 0.02:
        return 0.0
    return max(-1.0, min(1.0, v))


ARMING_DELAY_US = round(ARMING_DELAY_S * 1e6)

# The members the per-tick path compares with, bound once: looking a member up on its enum
# class costs CPython 3.11 about 0.2 us, several times the comparison itself.
_STABILIZE, _ALT_HOLD, _GUIDED, _LOITER, _LAND, _REVERSE, _INSPECT = (
    CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER,
    CopterMode.LAND, CopterMode.REVERSE, CopterMode.INSPECT)
_PILOT_ATTITUDE_MODES = (_STABILIZE, _REVERSE)  # the pilot's sticks set the attitude
_HOLD = EchoState.HOLD
_REGIME_N, _REGIME_R = Regime.N, Regime.R
_REGIME_OF_MODE = {int(m): regime_of_mode(m) for m in CopterMode}


class Autopilot:
    # Slots: with more than 30 attributes an instance loses CPython's shared-key layout and
    # every attribute access of the loop goes through a dict lookup.
    __slots__ = (
        "_hold_q", "_hold_roll", "_hold_since_us", "_hold_text_us", "_hold_thrust",
        "_land_timer", "_last_est", "_motor_of_output", "_next_battery_check_us",
        "_next_gcs_check_us", "_override", "_override_us", "_rc_last_good", "alloc",
        "alt_target", "angle_max", "armed", "armed_at_us", "att", "battery", "cfg",
        "collective", "curve", "failsafe_settings", "fmax", "g", "gcs_watch", "guided_yaw",
        "hold_att", "hover", "land_complete", "m", "mixer", "mode", "mode_changed",
        "outputs", "pos", "rc", "rc_lost", "res", "stream", "sysid", "t_us", "target",
        "texts", "tick_dt", "yaw_target",
    )

    def __init__(self, res: Resolved) -> None:
        self.res = res
        ap = res.sim.autopilot
        self.cfg = ap
        v = res.airframe.vehicle
        self.sysid = ap.sysid
        self.m = v.mass_kg
        self.g = v.gravity_m_s2
        # What the autopilot believes about its motors (its parameters), not the sim's truth.
        self.fmax = v.max_motor_force_n
        self.alloc = Allocation.from_vehicle(v)
        # the output each channel takes from (Allocation.to_outputs' permutation, inverted)
        self._motor_of_output = tuple(self.alloc.output_of_motor.index(i) for i in range(4))
        self.mixer = Mixer(self.alloc, self.fmax)
        self.curve = ThrustCurve(self.fmax, res.airframe.pwm.deadband_us,
                                 res.airframe.pwm.thrust_expo)
        self.hover = res.hover_throttle
        self.angle_max = math.radians(ap.angle_max_deg)
        self.att = AttitudeController(ap.gains, v.inertia_kg_m2)
        self.pos = PositionController(ap.gains, self.m, self.g, ap.max_speed_m_s,
                                      ap.max_climb_m_s, self.angle_max)
        companion = (ap.companion_sysid or ap.sysid, ap.companion_compid)
        self.stream = ActuatorStream(ap.sysid, ap.insp_tmo_ms, ap.stream_reset_s, companion)
        # HOLD (v3): the attitude and the collective force kept from the loss
        self._hold_q: tuple[float, float, float, float] | None = None
        # ArduPilot's rate integrator is bounded as a fraction of the full roll command
        # (ATC_RAT_RLL_IMAX 0.5), not in rad/s^2: on the pipe it must carry the gravity
        # torque, m g r at 90 deg, which the flight bound (rate_integrator_limit) cannot
        full_roll = HOLD_ROLL_COMMAND * self.fmax * sum(abs(r) for r in self.alloc.matrix[1])
        self.hold_att = AttitudeController(
            replace(ap.gains, rate_integrator_limit=ATC_RAT_RLL_IMAX * full_roll
                    / v.inertia_kg_m2[0]), v.inertia_kg_m2)
        self._hold_thrust = 0.0
        self._hold_roll = 0.0
        self._hold_since_us = 0
        self._hold_text_us: int | None = None
        self.mode = int(CopterMode.STABILIZE)
        self.armed = False
        self.rc = [PWM_NEUTRAL] * RC_COUNT
        self.rc[RC_CHANNEL_THROTTLE - 1] = RC_PWM_MIN
        self.rc[RC_CHANNEL_MODE - 1] = RC_PWM_MIN  # mode switch channel, informative only
        self._override: list[int] | None = None
        self._override_us = 0
        self.rc_lost = False  # the receiver's link (radio failsafe), see set_rc_lost
        # the GCS and battery failsafes' parameters (sitl/params.py applies them) and state
        self.failsafe_settings = FailsafeSettings()
        self.gcs_watch = GcsWatch()
        self.battery = BatteryMonitor()
        self._next_gcs_check_us = 0  # the scheduler slots of the two checks
        self._next_battery_check_us = 0
        self._rc_last_good = list(self.rc)
        self.outputs: tuple[int, int, int, int] = NEUTRAL4
        self.armed_at_us = 0
        self.texts: list[tuple[int, str]] = []
        self.mode_changed = False
        self.land_complete = True
        self._land_timer = 0.0
        self.yaw_target = 0.0
        self.target: tuple[float, float, float] | None = None  # GUIDED/LOITER/LAND (NWU)
        self.alt_target = 0.0
        self.guided_yaw: float | None = None
        self.collective = 0.0  # N, signed along body z, last commanded
        self._last_est: Estimate | None = None
        self.t_us = 0
        self.tick_dt = 1.0 / ap.loop_rate_hz

    # --- inputs -------------------------------------------------------------------------
    def text(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))  # the server chunks long ones

    def drain_texts(self) -> list[tuple[int, str]]:
        out, self.texts = self.texts, []
        return out

    def set_rc(self, channels: dict[int, int]) -> None:
        """The pilot's sticks: {channel (1-based): pwm}."""
        for ch, value in channels.items():
            if 1 <= ch <= RC_COUNT:
                self.rc[ch - 1] = int(value)

    def rc_override(self, t_us: int, values: list[int]) -> None:
        """RC_CHANNELS_OVERRIDE: 0 releases a channel, 65535 (or 0 for 9..18) ignores it."""
        current = self._override or [0] * RC_COUNT
        for i, v in enumerate(values[:RC_COUNT]):
            if v == 65535:
                continue
            current[i] = v if pwm_is_valid(v) else 0
        self._override = current
        self._override_us = t_us

    def set_rc_lost(self, lost: bool) -> None:
        """The receiver's link lost or back: ArduCopter's radio failsafe as bimppi.parm
        (FS_THR_ENABLE 3) and patch 0005 set it. Sticks read as centred at the last good
        collective; REVERSE and INSPECT continue, the stock modes LAND; landed (REVERSE
        too) or in the arming delay it disarms (failsafe_radio_on_event)."""
        if lost == self.rc_lost:
            return
        if lost:
            self._rc_last_good = self.channels()
        self.rc_lost = lost
        if not lost:
            self.text(MAV_SEVERITY_INFO, "Radio Failsafe Cleared")
        elif self.armed:
            self._radio_failsafe()

    def gcs_seen(self, t_us: int) -> None:
        """Traffic from the ground station's system id (the server decides what counts)."""
        self.gcs_watch.seen(t_us)

    @property
    def battery_voltage(self) -> float:
        return self.failsafe_settings.sim_voltage

    def prearm_failure(self) -> str | None:
        """The autopilot's own arming checks beyond mode and throttle (None: passes)."""
        return battery_arming_failure(self.battery_voltage, self.failsafe_settings)

    # --- failsafe responses (events.cpp with patch 0005) --------------------------------
    def _announce(self, kind: str, action: str | None = None) -> None:
        """Copter::announce_failsafe."""
        self.text(MAV_SEVERITY_WARNING,
                  f"{kind} Failsafe" if action is None else f"{kind} Failsafe - {action}")

    def _should_disarm_on_failsafe(self) -> bool:
        if self.t_us - self.armed_at_us < ARMING_DELAY_US:
            return True
        if self.mode == CopterMode.INSPECT:
            return False  # landed_is_not_grounded: pressed onto the pipe
        return self.land_complete

    def _keeps_control_in_failsafe(self) -> bool:
        return self.mode in (CopterMode.REVERSE, CopterMode.INSPECT)

    def _landing_on_battery(self) -> bool:
        """A landing a battery failsafe asked for goes on (not a user option)."""
        return self.mode == CopterMode.LAND and self.battery.has_failsafed and \
            self.battery.highest_priority <= LAND_PRIORITY

    def _failsafe_disarm(self, kind: str) -> None:
        self._disarm(f"{kind} Failsafe - Disarming")

    def _do_failsafe_action(self, action: int) -> None:
        """Copter::do_failsafe_action; every return or brake action lands here."""
        if action == FailsafeAction.TERMINATE:
            self._disarm("Disarming motors")
        elif action in LANDING_ACTIONS and self.mode != CopterMode.LAND:
            self._enter(int(CopterMode.LAND))

    def _radio_failsafe(self) -> None:
        """failsafe_radio_on_event."""
        s = self.failsafe_settings
        action: int = RADIO_FAILSAFE_ACTION
        if self._should_disarm_on_failsafe():
            self._failsafe_disarm("Radio")
            return
        if self._keeps_control_in_failsafe():
            self._announce("Radio", "Continuing")
            return
        if self._landing_on_battery():
            self._announce("Radio + Battery", "Continuing Landing")
            action = FailsafeAction.LAND
        elif self.mode == CopterMode.LAND and s.has(FailsafeOption.CONTINUE_IF_LANDING):
            self._announce("Radio", "Continuing Landing")
            action = FailsafeAction.LAND
        elif self.mode == CopterMode.GUIDED and s.has(FailsafeOption.RC_CONTINUE_IF_GUIDED):
            self._announce("Radio", "Continuing Guided Mode")
            return
        else:
            self._announce("Radio")
        self._do_failsafe_action(action)

    def _gcs_failsafe(self) -> None:
        """failsafe_gcs_on_event."""
        s = self.failsafe_settings
        self._override = None  # RC_Channels::clear_overrides
        action = gcs_action(s.gcs_enable)
        if not self.armed:
            self._announce("GCS")
            return
        if self._should_disarm_on_failsafe():
            self._failsafe_disarm("GCS")
            return
        if self._keeps_control_in_failsafe():
            self._announce("GCS", "Continuing")
            return
        if self._landing_on_battery():
            self._announce("GCS + Battery", "Continuing Landing")
            action = FailsafeAction.LAND
        elif self.mode == CopterMode.LAND and s.has(FailsafeOption.CONTINUE_IF_LANDING):
            self._announce("GCS", "Continuing Landing")
            action = FailsafeAction.LAND
        elif s.has(FailsafeOption.GCS_CONTINUE_IF_PILOT_CONTROL) and \
                self.mode not in AUTOPILOT_MODES:
            self._announce("GCS", "Continuing Pilot Control")
            return
        else:
            self._announce("GCS")
        self._do_failsafe_action(action)

    def _battery_failsafe(self, event: BatteryEvent) -> None:
        """handle_battery_failsafe."""
        action = event.action
        if self._should_disarm_on_failsafe():
            self._failsafe_disarm("Battery")
            return
        if self._keeps_control_in_failsafe() and action != FailsafeAction.NONE:
            self._announce("Battery", "Continuing")
            return
        if self.mode == CopterMode.LAND and action != FailsafeAction.NONE and \
                self.failsafe_settings.has(FailsafeOption.CONTINUE_IF_LANDING):
            self._announce("Battery", "Continuing Landing")
            action = FailsafeAction.LAND
        else:
            self._announce("Battery")
        self._do_failsafe_action(action)

    def _check_failsafes(self, t_us: int) -> None:
        """The GCS check (armed or not) at 3 Hz and, while armed, the battery's at 10 Hz:
        ArduCopter's scheduler rates (three_hz_loop, update_batt_compass)."""
        s = self.failsafe_settings
        if t_us >= self._next_gcs_check_us:
            self._next_gcs_check_us = t_us + GCS_CHECK_PERIOD_US
            gcs = self.gcs_watch.update(t_us, s)
            if gcs == GcsEvent.LOST:
                self._gcs_failsafe()
            elif gcs == GcsEvent.CLEARED:
                self.text(MAV_SEVERITY_WARNING, "GCS Failsafe Cleared")
        if t_us < self._next_battery_check_us:
            return
        self._next_battery_check_us = t_us + BATTERY_CHECK_PERIOD_US
        if self.armed:
            event = self.battery.check(t_us, self.battery_voltage, s)
            if event is not None:
                self.text(MAV_SEVERITY_WARNING, event.text)
                if event.run:
                    self._battery_failsafe(event)

    def channels(self) -> list[int]:
        if self.rc_lost:
            rc = [PWM_NEUTRAL] * RC_COUNT  # sticks centred
            for ch in (RC_CHANNEL_THROTTLE, RC_CHANNEL_MODE):
                rc[ch - 1] = self._rc_last_good[ch - 1]
            return rc
        rc = list(self.rc)
        if self._override is not None:
            if self.t_us - self._override_us > self.cfg.rc_override_timeout_s * 1e6:
                self._override = None
            else:
                for i, v in enumerate(self._override):
                    if v:
                        rc[i] = v
        return rc

    def on_frame(self, t_us: int, target_system: int, target_component: int, group: int,
                 time_usec: float, controls: list[float],
                 source: tuple[int, int] | None = None) -> None:
        self.stream.offer(t_us, target_system, target_component, group, time_usec, controls,
                          source)

    # --- commands -----------------------------------------------------------------------
    def set_mode(self, mode: int, t_us: int, pilot: bool = False) -> tuple[int, str | None]:
        """Change mode; returns (MAV_RESULT, reason for a refusal)."""
        try:
            wanted = CopterMode(int(mode))
        except ValueError:
            reason = f"Mode change to {mode} failed: not available"
            self.text(MAV_SEVERITY_WARNING, reason)
            return MAV_RESULT_FAILED, reason
        if wanted == CopterMode.INSPECT:
            if self.mode == CopterMode.INSPECT:
                return MAV_RESULT_ACCEPTED, None  # re-request: no-op (HOLD is not reset)
            n = self.stream.frames_in_window(t_us)
            if n < ENTRY_FRAMES:
                reason = (f"INSPECT refused: {n}/{ENTRY_FRAMES} actuator frames in "
                          f"{ENTRY_WINDOW_MS} ms")
                self.text(MAV_SEVERITY_WARNING, reason)
                return MAV_RESULT_FAILED, reason
        if wanted == self.mode:
            return MAV_RESULT_ACCEPTED, None
        self._enter(int(wanted))
        del pilot
        return MAV_RESULT_ACCEPTED, None

    def start_from(self, est: Estimate) -> None:
        """Take the vehicle's first estimate as the last one seen and hold its heading and
        height (before the first tick)."""
        self._last_est = est
        self.yaw_target = -est.yaw
        self.alt_target = est.position[2]

    def _enter(self, mode: int) -> None:
        previous = self.mode
        if previous == CopterMode.INSPECT:
            self.stream.leave()
        self.mode = mode
        self.mode_changed = True
        self.att.reset()
        self.pos.reset()
        est = self._last_est
        if est is not None:
            self.yaw_target = _yaw_flu(est)
            self.alt_target = est.position[2]
            if mode in (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.LAND):
                self.target = est.position
                self.guided_yaw = None
        if mode == CopterMode.INSPECT:
            self.stream.enter()
            self.text(MAV_SEVERITY_INFO, "INSP: active")

    def arm(self, arm: bool, t_us: int, force: bool = False) -> tuple[int, str | None]:
        if arm:
            if self.armed:
                return MAV_RESULT_ACCEPTED, None
            reason = None
            if self.mode in (CopterMode.LAND, CopterMode.INSPECT):
                reason = f"Arm: Mode not armable ({mode_name(self.mode)})"
            elif self.mode in (CopterMode.STABILIZE, CopterMode.REVERSE, CopterMode.ALT_HOLD) \
                    and throttle_fraction(self.channels()[RC_CHANNEL_THROTTLE - 1]) > 0.1:
                reason = "Arm: Throttle too high"
            if reason is not None and not force:
                self.text(MAV_SEVERITY_CRITICAL, reason)
                return MAV_RESULT_FAILED, reason
            self.armed = True
            self.armed_at_us = t_us
            self.land_complete = True
            self.att.reset()
            self.pos.reset()
            if self._last_est is not None:
                self.yaw_target = _yaw_flu(self._last_est)
                self.alt_target = self._last_est.position[2]
                if self.target is None or self.mode in (CopterMode.GUIDED, CopterMode.LOITER):
                    self.target = self._last_est.position
            self.mode_changed = True  # armed flag: heartbeat at once
            self.text(MAV_SEVERITY_INFO, "Arming motors")
            return MAV_RESULT_ACCEPTED, None
        if not self.armed:
            return MAV_RESULT_ACCEPTED, None
        idle = self.outputs == NEUTRAL4
        if not (force or self.land_complete or idle or self.mode == CopterMode.INSPECT):
            reason = "Disarm: not landed (use force)"
            self.text(MAV_SEVERITY_CRITICAL, reason)
            return MAV_RESULT_FAILED, reason
        self._disarm("Disarming motors")
        return MAV_RESULT_ACCEPTED, None

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.mode_changed = True
        self.text(MAV_SEVERITY_INFO, why)
        if self.mode == CopterMode.INSPECT:
            # HOLD ends on disarm: the vehicle leaves INSPECT for STABILIZE.
            self._enter(int(CopterMode.STABILIZE))
            self.text(MAV_SEVERITY_INFO, "INSP: disarmed, mode STABILIZE")

    def set_guided_target(self, position: tuple[float, float, float],
                          yaw: float | None = None) -> None:
        """GUIDED position target, world NWU (x along the pipe, z up); yaw FLU sense."""
        self.target = position
        self.guided_yaw = yaw

    # --- the main loop ------------------------------------------------------------------
    def tick(self, t_us: int, est: Estimate) -> tuple[int, int, int, int]:
        """One autopilot loop at time t_us with the EKF estimate `est`; returns SERVO1..4."""
        self.t_us = t_us
        self._last_est = est
        if t_us >= self._next_gcs_check_us or t_us >= self._next_battery_check_us:
            self._check_failsafes(t_us)  # only when one of its scheduler slots is due
        rc = self.channels()
        mode = self.mode
        if mode == _INSPECT:
            msg = self.stream.update(t_us)
            if msg is not None:
                self.text(MAV_SEVERITY_WARNING if "lost" in msg else MAV_SEVERITY_INFO, msg)
        report = self.stream.rejection_report(t_us)
        if report is not None:
            for line in report.split("\n"):
                self.text(MAV_SEVERITY_WARNING, line)
        if not self.armed or t_us - self.armed_at_us < ARMING_DELAY_US:
            # Disarmed, or inside ArduCopter's arming delay: motors at their stopped output.
            self.collective = 0.0
            self.land_complete = True
            self.outputs = NEUTRAL4
            return NEUTRAL4
        if mode == _INSPECT:
            if self.stream.state == _HOLD:
                out: tuple[int, int, int, int] = self._hold(t_us, est)
            else:
                self._hold_q = None
                out = self.stream.active_pwm()
            self.land_complete = True
            self.outputs = out
            return out
        out = self._fly(mode, rc, est)
        self.outputs = out
        self._land_detect(est, mode)
        return out

    def _hold(self, t_us: int, est: Estimate) -> tuple[int, int, int, int]:
        """HOLD (v3): keep the attitude at the loss with the attitude controller (its
        integrator takes up the gravity torque) and the loss-time push toward the pipe."""
        if self._hold_q is None:
            self._hold_q = est.q
            # the mean control of the last frame (its differential is roll torque), at
            # least INSP_PUSH, on every motor: what the firmware's mixer holds
            c = self.stream.controls
            push = min(max(-sum(c) / len(c), self.cfg.insp_push), 1.0)
            self._hold_thrust = 4 * self.curve.force_for_pwm(pwm_from_control(-push))
            # the rate integrator starts at the roll torque of the last frame, the torque
            # that held the vehicle there (the firmware seeds its roll rate PID the same
            # way), and may grow to ATC_RAT_RLL_IMAX of the full roll command
            self.hold_att.reset()
            f = [self.curve.force_for_pwm(pwm_from_control(v))
                 for v in self.alloc.from_outputs(c)]
            tau = sum(r * fi for r, fi in zip(self.alloc.matrix[1], f, strict=True))
            lim = self.hold_att.g.rate_integrator_limit
            self.hold_att._i[0] = min(max(tau / self.att.inertia[0], -lim), lim)
            w, x, y, z = est.q
            self._hold_roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            self._hold_since_us = t_us
            self._hold_text_us = None
        if self._hold_text_us is None or \
                t_us - self._hold_text_us >= HOLD_TEXT_PERIOD_S * 1e6:
            # the end state if the stream never returns: held until the pilot changes mode
            self._hold_text_us = t_us
            upper = abs(self._hold_roll) <= math.pi / 2
            self.text(MAV_SEVERITY_WARNING, TEXT_HOLD_FORMAT.format(
                (t_us - self._hold_since_us) // 1_000_000, int(math.degrees(self._hold_roll)),
                "STABILIZE" if upper else "REVERSE"))
        tau = self.hold_att.update(est.q, est.rates, self._hold_q, self.tick_dt)
        mix = self.mixer.mix_flight(Regime.R, self._hold_thrust, tau[0], tau[1], tau[2])
        return self.alloc.to_outputs(self.curve.pwm_for_forces(mix.forces, Regime.R).pwm)

    def _land_detect(self, est: Estimate, mode: int) -> None:
        dt = self.tick_dt
        low = abs(self.collective) < 0.6 * self.m * self.g
        r0, r1, r2 = est.rates
        # max(|r0|, |r1|, |r2|) < 0.5, the builtin's choice written out (every tick)
        fastest = abs(r0)
        if abs(r1) > fastest:
            fastest = abs(r1)
        if abs(r2) > fastest:
            fastest = abs(r2)
        still = abs(est.velocity[2]) < 0.3 and fastest < 0.5
        if low and still:
            self._land_timer += dt
            if self._land_timer >= LAND_DETECT_S and not self.land_complete:
                self.land_complete = True
                if mode == _LAND:
                    self._disarm("Land complete, disarming")
        else:
            self._land_timer = 0.0
            if abs(self.collective) > 0.9 * self.m * self.g:
                self.land_complete = False

    def _pilot_throttle(self, rc3: int) -> float:
        """ArduPilot's stick -> throttle curve: mid stick = hover throttle."""
        t = throttle_fraction(rc3)
        expo = min(max(-(self.hover - 0.5) / 0.375, -0.5), 1.0)
        return t * (1.0 - expo) + expo * t * t * t

    def _fly(self, mode: int, rc: list[int], est: Estimate) -> tuple[int, int, int, int]:
        dt = self.tick_dt
        rc3 = rc[RC_CHANNEL_THROTTLE - 1]
        q, rates = est.q, est.rates
        w, x, y, z = q
        bzz = 1.0 - 2.0 * (x * x + y * y)
        full = 4.0 * self.fmax
        if mode in _PILOT_ATTITUDE_MODES:
            thr = self._pilot_throttle(rc3)
            if throttle_fraction(rc3) < 0.02:
                return self._idle(est)
            roll_in, pitch_ned, yaw_rate = self._attitude_sticks(rc)
            self.yaw_target += yaw_rate * dt
            inverted = mode == _REVERSE
            qt = quat_from_euler_flu(roll_in + (math.pi if inverted else 0.0), -pitch_ned,
                                     self.yaw_target)
            # angle boost in N only (R: none, as the contract says)
            thrust = -thr * full if inverted else thr * full / max(bzz, 0.5)
        elif mode == _ALT_HOLD:
            s = throttle_fraction(rc3)
            climb = 0.0
            if s > 0.6:
                climb = (s - 0.6) / 0.4 * self.cfg.pilot_climb_m_s
            elif s < 0.4:
                climb = (s - 0.4) / 0.4 * self.cfg.pilot_climb_m_s
            if self.land_complete and climb <= 0.0:
                return self._idle(est)
            roll_in, pitch_ned, yaw_rate = self._attitude_sticks(rc)
            self.alt_target += climb * dt
            self.alt_target = min(self.alt_target, est.position[2] + 1.0)
            self.alt_target = max(self.alt_target, est.position[2] - 1.0)
            self.yaw_target += yaw_rate * dt
            qt = quat_from_euler_flu(roll_in, -pitch_ned, self.yaw_target)
            vref = self.pos.velocity_target(est.position, (0.0, 0.0, self.alt_target))
            f = self.pos.force(est.velocity, (est.velocity[0], est.velocity[1], vref[2] +
                                              climb), dt)
            thrust = f[2] / max(bzz, 0.5)
        else:  # GUIDED, LOITER, LAND: position hold
            target = self.target or est.position
            v_ff = (0.0, 0.0, 0.0)
            if mode == _LOITER:
                s = throttle_fraction(rc3)
                climb = (s - 0.6) / 0.4 * self.cfg.pilot_climb_m_s if s > 0.6 else \
                    (s - 0.4) / 0.4 * self.cfg.pilot_climb_m_s if s < 0.4 else 0.0
                c, sn = math.cos(self.yaw_target), math.sin(self.yaw_target)
                fwd = -_stick(rc[RC_CHANNEL_PITCH - 1]) * self.cfg.max_speed_m_s
                left = -_stick(rc[RC_CHANNEL_ROLL - 1]) * self.cfg.max_speed_m_s
                vx, vy = c * fwd - sn * left, sn * fwd + c * left
                target = (target[0] + vx * dt, target[1] + vy * dt, target[2] + climb * dt)
                self.target = target
                self.yaw_target += self._attitude_sticks(rc)[2] * dt
            landing = mode == _LAND
            if landing:
                target = (target[0], target[1], est.position[2])
                v_ff = (0.0, 0.0, -self.cfg.land_speed_m_s)
            elif self.land_complete and target[2] < est.position[2] + 0.05:
                return self._idle(est)
            if self.guided_yaw is not None and mode == _GUIDED:
                self.yaw_target = self.guided_yaw
            vref = self.pos.velocity_target(est.position, target, v_ff)
            if landing:
                vref = (vref[0], vref[1], -self.cfg.land_speed_m_s)
            fx, fy, fz = self.pos.force(est.velocity, vref, dt)
            qt = attitude_from_force(fx, fy, fz, self.yaw_target, False)
            bx, by = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x)
            thrust = fx * bx + fy * by + fz * bzz
        tau = self.att.update(q, rates, qt, dt)
        regime = _REGIME_OF_MODE[mode]
        # thrust clamped into the regime's side: min(max(thrust, lo), hi), written out
        if regime == _REGIME_N:
            if thrust < 0.0:
                thrust = 0.0
            if full < thrust:
                thrust = full
        else:
            if -full > thrust:
                thrust = -full
            if thrust > 0.0:
                thrust = 0.0
        self.collective = thrust
        mix = self.mixer.mix_flight(regime, thrust, tau[0], tau[1], tau[2])
        pwm = self.curve.pwm_for_forces(mix.forces, regime).pwm
        m0, m1, m2, m3 = self._motor_of_output  # Allocation.to_outputs, written out
        return (pwm[m0], pwm[m1], pwm[m2], pwm[m3])

    def _attitude_sticks(self, rc: list[int]) -> tuple[float, float, float]:
        """The pilot's roll and pitch (NED) angle targets and yaw rate (FLU), rad, rad/s."""
        return (_stick(rc[RC_CHANNEL_ROLL - 1]) * self.angle_max,
                _stick(rc[RC_CHANNEL_PITCH - 1]) * self.angle_max,
                -_stick(rc[RC_CHANNEL_YAW - 1]) * math.radians(self.cfg.pilot_yaw_rate_deg_s))

    def _idle(self, est: Estimate) -> tuple[int, int, int, int]:
        """Ground idle: 1500 on every motor (3D ESCs), controllers relaxed."""
        self.att.reset()
        self.pos.reset()
        self.yaw_target = _yaw_flu(est)
        self.alt_target = est.position[2]
        self.collective = 0.0
        return NEUTRAL4


def _yaw_flu(est: Estimate) -> float:
    return -est.yaw
