"""When ArduCopter's GCS-loss and battery failsafes fire (pure, no I/O); what the vehicle
then does is the autopilot's (sitl/autopilot.py, as ArduCopter/events.cpp with patch 0005).

- GCS loss (Copter::failsafe_gcs_check): traffic from the ground station's system id
  (HEARTBEAT, RC_CHANNELS_OVERRIDE, MANUAL_CONTROL; the server stamps it) is the only
  input. Nothing is checked while FS_GCS_ENABLE is 0 or before that traffic was ever seen;
  a gap longer than FS_GCS_TIMEOUT is one loss event, and traffic within it again is one
  "cleared" event.
- Battery (AP_BattMonitor, one instance): the voltage below BATT_CRT_VOLT or BATT_LOW_VOLT
  (0 = that level off) continuously for more than BATT_LOW_TIMER s (0 = voltage failsafes
  off) is a critical or low event. Checked only while armed, as ArduPilot. The level
  latches until reboot, so each fires at most once, and critical escalates past low; the
  action runs only if it is at least as urgent as the last one run (Copter's priorities).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class FailsafeAction(IntEnum):
    """Copter::FailsafeAction, the values of BATT_FS_LOW_ACT / BATT_FS_CRT_ACT."""

    NONE = 0
    LAND = 1
    RTL = 2
    SMARTRTL = 3
    SMARTRTL_LAND = 4
    TERMINATE = 5
    AUTO_DO_LAND_START = 6
    BRAKE_LAND = 7


class FailsafeOption(IntEnum):
    """FS_OPTIONS bits (Copter::FailsafeOption)."""

    RC_CONTINUE_IF_AUTO = 1
    GCS_CONTINUE_IF_AUTO = 2
    RC_CONTINUE_IF_GUIDED = 4
    CONTINUE_IF_LANDING = 8
    GCS_CONTINUE_IF_PILOT_CONTROL = 16
    RELEASE_GRIPPER = 32


# Copter::_failsafe_priorities, most urgent first; an action not listed ranks after all.
PRIORITIES = (FailsafeAction.TERMINATE, FailsafeAction.LAND, FailsafeAction.RTL,
              FailsafeAction.SMARTRTL_LAND, FailsafeAction.SMARTRTL, FailsafeAction.NONE)
LAND_PRIORITY = PRIORITIES.index(FailsafeAction.LAND)  # FAILSAFE_LAND_PRIORITY
NO_PRIORITY_YET = 127  # AP_BattMonitor's _highest_failsafe_priority before any event

# FS_GCS_ENABLE -> the action (failsafe_gcs_on_event; an unknown value means RTL)
GCS_ACTIONS = {0: FailsafeAction.NONE, 1: FailsafeAction.RTL, 2: FailsafeAction.RTL,
               3: FailsafeAction.SMARTRTL, 4: FailsafeAction.SMARTRTL_LAND,
               5: FailsafeAction.LAND, 6: FailsafeAction.AUTO_DO_LAND_START,
               7: FailsafeAction.BRAKE_LAND}

BATTERY_INSTANCE = 1  # the texts name it: "Battery 1 is low ..."


def priority(action: int) -> int:
    """The rank of `action` in PRIORITIES (lower is more urgent)."""
    for rank, listed in enumerate(PRIORITIES):
        if listed == action:
            return rank
    return len(PRIORITIES)


def gcs_action(fs_gcs_enable: int) -> int:
    return GCS_ACTIONS.get(fs_gcs_enable, FailsafeAction.RTL)


@dataclass(frozen=True)
class FailsafeSettings:
    """The parameters the two failsafes read, at ArduCopter's defaults (sitl/params.py
    takes its defaults from here; the frame's file may set others)."""

    gcs_enable: int = 0  # FS_GCS_ENABLE
    gcs_timeout_s: float = 5.0  # FS_GCS_TIMEOUT
    options: int = int(FailsafeOption.GCS_CONTINUE_IF_PILOT_CONTROL)  # FS_OPTIONS
    sim_voltage: float = 12.6  # SIM_BATT_VOLTAGE: the simulated battery (no sag, no drain)
    low_volt: float = 10.5  # BATT_LOW_VOLT
    critical_volt: float = 0.0  # BATT_CRT_VOLT
    low_timer_s: int = 10  # BATT_LOW_TIMER
    low_action: int = int(FailsafeAction.NONE)  # BATT_FS_LOW_ACT
    critical_action: int = int(FailsafeAction.NONE)  # BATT_FS_CRT_ACT

    def has(self, option: FailsafeOption) -> bool:
        return bool(self.options & option)


class GcsEvent(IntEnum):
    LOST = 1
    CLEARED = 2


@dataclass
class GcsWatch:
    """failsafe_gcs_check's state: when the ground station was last heard, and whether
    its failsafe is on."""

    last_seen_us: int | None = None
    failsafe: bool = False

    def seen(self, t_us: int) -> None:
        self.last_seen_us = t_us

    def update(self, t_us: int, s: FailsafeSettings) -> GcsEvent | None:
        if s.gcs_enable == 0 or self.last_seen_us is None:
            return None
        gap_us = t_us - self.last_seen_us
        timeout_us = max(s.gcs_timeout_s, 0.0) * 1e6
        if gap_us < timeout_us and self.failsafe:
            self.failsafe = False
            return GcsEvent.CLEARED
        if gap_us > timeout_us and not self.failsafe:
            self.failsafe = True
            return GcsEvent.LOST
        return None


class BatteryLevel(IntEnum):
    """AP_BattMonitor::Failsafe (this battery is never unhealthy)."""

    NONE = 0
    LOW = 2
    CRITICAL = 3


@dataclass(frozen=True)
class BatteryEvent:
    level: BatteryLevel
    action: int  # BATT_FS_LOW_ACT or BATT_FS_CRT_ACT
    run: bool  # False: a more urgent action already ran, this one is announced only
    voltage: float

    @property
    def text(self) -> str:
        # consumed: the SITL battery draws no charge, so ArduPilot's "used ... mAh" is 0
        return (f"Battery {BATTERY_INSTANCE} is {self.level.name.lower()} "
                f"{self.voltage:.2f}V used 0 mAh")


def below(voltage: float, threshold: float) -> bool:
    """check_failsafe_types: a threshold of 0 (or a reading of 0) is off."""
    return voltage > 0 and threshold > 0 and voltage < threshold


@dataclass
class BatteryMonitor:
    """AP_BattMonitor's failsafe state for one battery."""

    level: BatteryLevel = BatteryLevel.NONE  # latched: only ever rises
    low_since_us: int | None = None
    critical_since_us: int | None = None
    highest_priority: int = NO_PRIORITY_YET

    @property
    def has_failsafed(self) -> bool:
        return self.level != BatteryLevel.NONE

    def _timed_out(self, since_us: int | None, t_us: int, s: FailsafeSettings) -> bool:
        return since_us is not None and s.low_timer_s > 0 and \
            t_us - since_us > s.low_timer_s * 1_000_000

    def reading(self, t_us: int, voltage: float, s: FailsafeSettings) -> BatteryLevel:
        """update_failsafes: the level this reading reaches, advancing the timers."""
        if below(voltage, s.critical_volt):
            if self.critical_since_us is None:
                self.critical_since_us = t_us
            elif self._timed_out(self.critical_since_us, t_us, s):
                return BatteryLevel.CRITICAL
        else:
            self.critical_since_us = None
        if below(voltage, s.low_volt):
            if self.low_since_us is None:
                self.low_since_us = t_us
            elif self._timed_out(self.low_since_us, t_us, s):
                return BatteryLevel.LOW
        else:
            self.low_since_us = None
        return BatteryLevel.NONE

    def check(self, t_us: int, voltage: float, s: FailsafeSettings) -> BatteryEvent | None:
        """check_failsafes (call while armed only): the event of a new, higher level."""
        level = self.reading(t_us, voltage, s)
        if level <= self.level:
            return None
        self.level = level
        action = s.low_action if level == BatteryLevel.LOW else s.critical_action
        rank = priority(action)
        run = rank <= self.highest_priority
        if run:
            self.highest_priority = rank
        return BatteryEvent(level, action, run, voltage)


def battery_arming_failure(voltage: float, s: FailsafeSettings) -> str | None:
    """AP_BattMonitor's arming check on the voltage (None: passes)."""
    for failed, why in ((below(voltage, s.low_volt), "low voltage failsafe"),
                        (below(voltage, s.critical_volt), "critical voltage failsafe"),
                        (s.critical_volt > 0 and s.low_volt > 0
                         and not s.low_volt > s.critical_volt,
                         "voltage failsafe critical >= low")):
        if failed:
            return f"Battery {BATTERY_INSTANCE} {why}"
    return None
