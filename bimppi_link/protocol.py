"""The BiMPPI MAVLink contract, v3: every number the companion, the ground station and the
SITL vehicle must agree on, in one place. docs/contract.md explains each one.

Pure data and tiny pure helpers only: importing this module opens no socket.
"""

from __future__ import annotations

import math
from enum import IntEnum, StrEnum

CONTRACT_VERSION = 3  # v2 adds MAV_CMD_PLAN_GOTO; v3: HOLD holds the angle (docs/contract.md)
# The autopilot side's version, which the autopilot reports in every ACTUATOR_CONTROL_TARGET
# echo (controls[ECHO_SLOT_CONTRACT]); the companion refuses I with any other (v1/v2
# firmware sends 0 there: its HOLD is the RC collective, a free fall in roll).
AUTOPILOT_CONTRACT_VERSION = 3

# --- identity -------------------------------------------------------------------------------
DEFAULT_SYSID = 1
AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
COMPANION_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER; never 255/0, a GCS identity
DEFAULT_GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
CAMERA_COMPID = 100  # MAV_COMP_ID_CAMERA: the payload a job triggers (docs/jobs.md)

# MAV_TYPE / MAV_AUTOPILOT values, spelt out so that this module needs no pymavlink import.
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

# --- message and command ids ----------------------------------------------------------------
MSG_HEARTBEAT = 0
MSG_SET_MODE = 11
MSG_ATTITUDE = 30
MSG_SERVO_OUTPUT_RAW = 36
MSG_RC_CHANNELS = 65
MSG_ACTUATOR_CONTROL_TARGET = 140

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARM_DISARM_FORCE = 21196  # its param2: ArduPilot arms/disarms without its checks (in flight)
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_IMAGE_START_CAPTURE = 2000  # to CAMERA_COMPID: param3 images, param4 sequence number
MAV_CMD_PLAN_START = 31010  # MAV_CMD_USER_1
MAV_CMD_PLAN_ABORT = 31011  # MAV_CMD_USER_2
MAV_CMD_PLAN_GOTO = 31012  # MAV_CMD_USER_3: go to an angle from anywhere on the pipe (v2)
MAV_CMD_DO_SET_RELAY = 181  # a job's relay payload, to the autopilot: param1 relay, param2 on/off
MAV_CMD_DO_SET_SERVO = 183  # a job's servo payload, to the autopilot: param1 servo, param2 PWM
MSG_CAMERA_IMAGE_CAPTURED = 263

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5

MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_ERROR = 3
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_NOTICE = 5
MAV_SEVERITY_INFO = 6


# --- autopilot modes (HEARTBEAT.custom_mode) ------------------------------------------------
class CopterMode(IntEnum):
    STABILIZE = 0
    ALT_HOLD = 2
    GUIDED = 4
    LOITER = 5
    LAND = 9
    REVERSE = 50
    INSPECT = 51


# The four-letter names ArduPilot logs and shows (Mode::name4()).
MODE_NAME4 = {CopterMode.REVERSE: "REVR", CopterMode.INSPECT: "INSP"}

# Modes the contract adds to ArduCopter's stock list; pymavlink learns them in
# bimppi_link.link.modes (the single place that extends mavutil.mode_mapping_acm).
CONTRACT_MODES = {int(CopterMode.REVERSE): "REVERSE", int(CopterMode.INSPECT): "INSPECT"}
# custom_mode -> name for every mode a ground station may see: ArduCopter's stock modes
# (those CopterMode does not need) and the contract's.
MODE_NAMES: dict[int, str] = {
    **{int(m): m.name for m in CopterMode},
    3: "AUTO", 6: "RTL", 7: "CIRCLE", 11: "DRIFT", 13: "SPORT", 16: "POSHOLD", 17: "BRAKE",
    20: "GUIDED_NOGPS", 21: "SMART_RTL",
    **CONTRACT_MODES,
}


class Regime(IntEnum):
    """The three operating regimes of the paper, which fix each motor's thrust direction.

    The value is also the companion's HEARTBEAT custom_mode and DO_SET_MODE param2 on the
    GCS -> companion link.
    """

    N = 0  # normal flight: forces 0..+fmax
    R = 1  # reverse (inverted) flight: forces -fmax..0
    I = 2  # inspection on the pipe: forces -fmax..+fmax  # noqa: E741


def regime_of_mode(custom_mode: int) -> Regime:
    """Which regime an autopilot custom_mode belongs to: any stock mode is N."""
    if custom_mode == CopterMode.REVERSE:
        return Regime.R
    if custom_mode == CopterMode.INSPECT:
        return Regime.I
    return Regime.N


# --- PWM ------------------------------------------------------------------------------------
PWM_MIN = 1000
PWM_NEUTRAL = 1500  # zero thrust in every mode; disarmed and idle outputs are this, never 1000
PWM_MAX = 2000
PWM_HALF_RANGE = 500
# A pulse outside this range is no pulse at all (PWM 0, a dead receiver or ESC line): RC
# channels there are invalid, and an ESC seeing it stops.
PWM_VALID_MIN = 800
PWM_VALID_MAX = 2200


def pwm_is_valid(pwm: float) -> bool:
    """Whether a pulse width (us) is a real pulse (RC_CHANNELS' invalid values are not)."""
    return PWM_VALID_MIN <= pwm <= PWM_VALID_MAX

PWM_RANGE = {
    Regime.N: (PWM_NEUTRAL, PWM_MAX),
    Regime.R: (PWM_MIN, PWM_NEUTRAL),
    Regime.I: (PWM_MIN, PWM_MAX),
}

# Sign of the force each motor may produce in each regime, as (lowest, highest) in units of fmax.
FORCE_RANGE_UNITS = {Regime.N: (0.0, 1.0), Regime.R: (-1.0, 0.0), Regime.I: (-1.0, 1.0)}

MOTOR_COUNT = 4


def control_from_pwm(pwm: int) -> float:
    """SET_ACTUATOR_CONTROL_TARGET.controls[i] for a motor PWM (the contract's linear map)."""
    return (pwm - PWM_NEUTRAL) / PWM_HALF_RANGE


def pwm_from_control(control: float) -> int:
    """What the autopilot writes for a validated control value: round(1500 + 500 c)."""
    return math.floor(PWM_NEUTRAL + PWM_HALF_RANGE * control + 0.5)


# --- actuator stream ------------------------------------------------------------------------
ACTUATOR_GROUP = 3  # SET_ACTUATOR_CONTROL_TARGET.group_mlx
CONTROL_SLOT_PHI_REF = 4
CONTROL_SLOT_PHI = 5
CONTROL_SLOT_TORQUE = 6
CONTROL_SLOT_RESERVED = 7


class EchoState(IntEnum):
    """ACTUATOR_CONTROL_TARGET.group_mlx in the autopilot's echo."""

    NOT_INSPECTING = 0
    ACTIVE = 1
    HOLD = 2


class FrameRejection(IntEnum):
    """Why the autopilot dropped an actuator frame (each has its own counter)."""

    TARGET = 0  # target_system/target_component not ours
    GROUP = 1  # group_mlx != ACTUATOR_GROUP
    NOT_FINITE = 2  # any control or time is NaN/inf
    OUT_OF_RANGE = 3  # any of controls[0..3] outside [-1, 1]
    TIME_NOT_INCREASING = 4  # time_usec <= last accepted
    SOURCE = 5  # sent by another system/component than the configured companion (v3)


# Each reason's short name: in the autopilot's counter names and the SITL truth log.
REJECTION_NAMES = {
    FrameRejection.TARGET: "target",
    FrameRejection.GROUP: "group",
    FrameRejection.NOT_FINITE: "nan",
    FrameRejection.OUT_OF_RANGE: "range",
    FrameRejection.TIME_NOT_INCREASING: "time",
    FrameRejection.SOURCE: "source",
}


INSP_TMO_MS_DEFAULT = 100  # no valid frame for this long -> HOLD
INSP_TMO_MS_RANGE = (20, 1000)  # enforced by the autopilot (a value outside: the nearest end)
INSP_PUSH_DEFAULT = 0.65  # INSP_PUSH: HOLD's least push (x 500 us): about half thrust
HOLD_TEXT_PERIOD_S = 5.0  # HOLD is announced this often, with the safe way off the pipe
ENTRY_FRAMES = 5  # valid frames needed ...
ENTRY_WINDOW_MS = 100  # ... within this window before INSPECT is accepted
RESUME_FRAMES = 5  # consecutive fresh frames that end HOLD
REJECTION_TEXT_PERIOD_S = 1.0  # at most one STATUSTEXT a second about dropped frames

# After this long with no valid frame, in any mode, the autopilot forgets the last time_usec,
# so that a restarted companion whose clock starts lower can stream again.
STREAM_CLOCK_RESET_S = 2.0

# Echo (ACTUATOR_CONTROL_TARGET) slots after the four applied values.
ECHO_SLOT_AGE_MS = 4  # age of the last valid frame, ms (-1: none yet)
ECHO_SLOT_DROPS = 5  # frames dropped since boot
ECHO_SLOT_LAST_REJECTION = 6  # FrameRejection of the last drop (-1: none yet)
ECHO_SLOT_CONTRACT = 7  # the autopilot's AUTOPILOT_CONTRACT_VERSION (0: before v3)

TEXT_STREAM_LOST = "INSP: stream lost, HOLD"
TEXT_STREAM_RESUMED = "INSP: resumed"
# Drop report (at most once a second), cumulative counts since boot, in FrameRejection order.
TEXT_DROPPED_FORMAT = "INSP: dropped tgt={} grp={} nan={} rng={} time={}"


def echo_contract_version(controls: object) -> int:
    """The autopilot's contract version from an echo's controls (0: not reported, pre-v3)."""
    try:
        v = float(controls[ECHO_SLOT_CONTRACT])  # type: ignore[index]
    except (TypeError, ValueError, IndexError):
        return 0
    return round(v) if math.isfinite(v) and 0 <= v < 256 else 0


# Frames from another sender (v3), in a line of their own: count, then the last sender.
TEXT_DROPPED_SOURCE_FORMAT = "INSP: dropped src={} last from {}/{}"
# HOLD, repeated every HOLD_TEXT_PERIOD_S: seconds held, roll held (deg), the safe way off.
TEXT_HOLD_FORMAT = "INSP: HOLD {}s roll {}, exit {}"

# --- NAMED_VALUE reports (names are at most 10 characters) ---------------------------------
# The autopilot's NAMED_VALUE_INT frame counters (the SITL vehicle; patched firmware if it
# has them): ACT_OK frames accepted, ACT_<REASON> frames dropped for each FrameRejection.
NV_AUTOPILOT_PREFIX = "ACT_"
NV_FRAMES_ACCEPTED = NV_AUTOPILOT_PREFIX + "OK"


def nv_rejection_name(reason: FrameRejection) -> str:
    """The autopilot's counter of frames dropped for `reason`, e.g. ACT_NAN."""
    return NV_AUTOPILOT_PREFIX + REJECTION_NAMES[reason].upper()


# The companion's NAMED_VALUE_FLOATs: the live angles and torque (LIVE_RATE_HZ) and, once
# a second, its loop statistics and its input-drop counters (accounting.named_values).
NV_COMPANION_PREFIX = "LNK_"
NV_REFERENCE = "LNK_REF"  # rad
NV_ROLL = "LNK_PHI"  # rad
NV_TORQUE = "LNK_TAU"  # N m
NV_LOOP_RATE = "LNK_RATE"  # Hz
NV_SAMPLE_AGE = "LNK_AGE"  # ms, mean over the last second
NV_SAMPLE_AGE_MAX = "LNK_AGEX"  # ms
NV_COMPUTE = "LNK_CMP"  # us, mean
NV_COMPUTE_MAX = "LNK_CMPX"  # us
NV_MISSED = "LNK_MISS"  # samples missed since start
NV_SKIPPED = "LNK_SKIP"  # samples skipped
NV_GLITCHES = "LNK_GLIT"  # angle glitches rejected
NV_DELAY = "LNK_DLY"  # ms, the estimated link delay
NV_FRAMES = "LNK_FRMS"  # frames sent since start
NV_TEXTS_SUPPRESSED = "LNK_TXSUP"  # STATUSTEXTs rate-limited away

# --- telemetry ------------------------------------------------------------------------------
ATTITUDE_RATE_HZ_DEFAULT = 200.0
ATTITUDE_RATE_HZ_RANGE = (50.0, 400.0)
RC_CHANNELS_RATE_HZ_DEFAULT = 10.0
SERVO_OUTPUT_RATE_HZ_DEFAULT = 10.0
HEARTBEAT_PERIOD_S = 1.0
# Stock ArduCopter keeps every motor at its stopped output (1500 with 3D ESCs) for this long
# after arming (ARMING_DELAY_SEC); the SITL vehicle does the same.
ARMING_DELAY_S = 2.0

# RC channel assignment (ArduPilot defaults: RCMAP_ROLL=1, PITCH=2, THROTTLE=3, YAW=4; FLTMODE_CH=5)
RC_CHANNEL_ROLL = 1
RC_CHANNEL_PITCH = 2
RC_CHANNEL_THROTTLE = 3
RC_CHANNEL_YAW = 4
RC_CHANNEL_MODE = 5


# --- GCS -> companion commands --------------------------------------------------------------
class PlanKind(IntEnum):
    FULL_PERIMETER = 0
    TOP_TO_BOTTOM = 1
    BOTTOM_TO_TOP = 2
    GOTO = 3  # MAV_CMD_PLAN_GOTO's plan; not a MAV_CMD_PLAN_START kind


PLAN_NAMES = {
    PlanKind.FULL_PERIMETER: "full",
    PlanKind.TOP_TO_BOTTOM: "top-bottom",
    PlanKind.BOTTOM_TO_TOP: "bottom-top",
    PlanKind.GOTO: "goto",
}
# The paper's three operations: what MAV_CMD_PLAN_START (param1) accepts.
INSPECTION_PLANS = (PlanKind.FULL_PERIMETER, PlanKind.TOP_TO_BOTTOM, PlanKind.BOTTOM_TO_TOP)
# Slower than this a plan is a mistake (a full turn would take 12 minutes), not a plan.
PLAN_RATE_MIN_DEG_S = 0.5
# MAV_CMD_PLAN_GOTO param3: +1 / -1 a direction, 0 whichever way is shorter.
GOTO_SHORTEST = 0


# --- inspection jobs (docs/jobs.md) ----------------------------------------------------------
# A job travels GCS -> companion by the MAVLink mission protocol (bimppi_link/job_transfer.py),
# one MISSION_ITEM_INT per fact, frame MAV_FRAME_MISSION, to (S, COMPANION_COMPID).
MAV_CMD_JOB_START = 31013  # MAV_CMD_USER_4: fly the loaded job (no params)
MAV_CMD_JOB_CONTROL = 31014  # MAV_CMD_USER_5: param1 a JobControl
# The next number after the user commands (common.xml names 31010..31014 only; 31015 is
# assigned in neither common.xml nor ardupilotmega.xml): forget what the on-line
# identification learned (a payload or pipe change). No params. (docs/contract.md)
MAV_CMD_ESTIMATE_RESET = 31015


class JobControl(IntEnum):
    """MAV_CMD_JOB_CONTROL param1."""

    PAUSE = 0
    RESUME = 1
    ABORT = 2


class JobItem(IntEnum):
    """MISSION_ITEM_INT.command of a job's items (user range, 31000+)."""

    PIPE = 31000  # param1 diameter_m, param2 gear_height_m (NaN: none)
    KEEP_OUT = 31001  # param1 from_deg, param2 to_deg (named "keep-out 1", 2, ... in order)
    JOB = 31002  # param1 dwell tolerance_deg, param2 hold_s, param3 timeout_s, param4 passes
    SEGMENT = 31003  # param1 from_deg, param2 to_deg, param3 direction, param4 rate_deg_s,
    # z stop_every_deg (NaN: none)
    STOP = 31004  # param1 angle_deg: a stop of the latest SEGMENT


class JobState(IntEnum):
    """The companion's job state, reported as CompanionValue.JOB_STATE."""

    NONE = 0
    LOADED = 1
    RUNNING = 2
    PAUSED = 3
    DONE = 4
    ABORTED = 5


JOB_TEXT_PREFIX = "JOB: "  # the companion's STATUSTEXT per stop and at the end of a job

# The MAVLink mission protocol's numbers the job transfer uses (common.xml).
MAV_FRAME_MISSION = 2
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_ALL = 255  # MISSION_CLEAR_ALL of every type
# Each side waits this long for the other's next message before sending its own again, and
# gives up after this many resends (the mission protocol's usual figures).
MISSION_TIMEOUT_S = 1.5
MISSION_RETRIES = 5
JOB_MAX_ITEMS = 1000  # a longer MISSION_COUNT is answered MAV_MISSION_NO_SPACE


class MissionResult(IntEnum):
    """MAV_MISSION_RESULT: MISSION_ACK.type."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


# --- RC collective in INSPECT -----------------------------------------------------------------
# Up to contract v2 HOLD applied "the RC collective thrust, pushing toward the pipe"; from v3
# HOLD reads no stick, and this map is what the companion's collective guards assume the
# stick pushes with (docs/contract.md). Our choice, shared by firmware, SITL and companion: the raw
# throttle PWM (RC3 as RC_CHANNELS reports it, no calibration, no deadzone) gives the stick
# fraction t = (RC3 - 1000) / 1000 clamped to [0, 1], and every motor gets the control value
# -t, i.e. round(1500 - 500 t) (reverse side = toward the pipe with the gear on it).
RC_PWM_MIN = 1000
RC_PWM_MAX = 2000
# An RC_CHANNELS value outside this range is no reading (UINT16_MAX: channel unused).
RC_VALID_MIN = 800
RC_VALID_MAX = 2200


def throttle_fraction(rc_throttle_pwm: float) -> float:
    """Stick position in [0, 1]; anything non-finite counts as stick down."""
    if not math.isfinite(rc_throttle_pwm):
        return 0.0
    t = (rc_throttle_pwm - RC_PWM_MIN) / (RC_PWM_MAX - RC_PWM_MIN)
    return min(max(t, 0.0), 1.0)


def hold_control(rc_throttle_pwm: float) -> float:
    """The control value every motor gets in HOLD: -t (reverse side, toward the pipe)."""
    return -throttle_fraction(rc_throttle_pwm)


def hold_pwm(rc_throttle_pwm: float) -> int:
    """The PWM every motor gets in HOLD for this raw RC throttle PWM: round(1500 - 500 t),
    the same rounding as a streamed frame."""
    return pwm_from_control(hold_control(rc_throttle_pwm))


# --- the companion's NAMED_VALUE_FLOAT names (<= 10 characters) ------------------------------
COMPANION_VALUE_PREFIX = "LNK_"  # every name below starts with it


class CompanionValue(StrEnum):
    """The companion's NAMED_VALUE_FLOAT names: statistics once a second to every link,
    the live values (REF, PHI, TAU) at LIVE_RATE_HZ to the ground station."""

    RATE = "LNK_RATE"  # answered ATTITUDE samples per second
    AGE = "LNK_AGE"  # ms, mean sample age when its frame was sent
    AGE_MAX = "LNK_AGEX"  # ms, the largest
    COMPUTE = "LNK_CMP"  # us, mean time in the inspection loop per answered sample
    COMPUTE_MAX = "LNK_CMPX"  # us, the largest
    MISSED = "LNK_MISS"  # samples lost on the way, total
    SKIPPED = "LNK_SKIP"  # samples unanswered: more were queued than catch_up_samples, total
    GLITCHES = "LNK_GLIT"  # samples the angle tracker refused, total
    DELAY = "LNK_DLY"  # ms, the measured loop delay (0: unknown)
    FRAMES = "LNK_FRMS"  # frames sent, total
    TEXTS_SUPPRESSED = "LNK_TXSUP"  # STATUSTEXTs the rate limit held back
    REF = "LNK_REF"  # rad, the reference
    PHI = "LNK_PHI"  # rad, the angle
    TAU = "LNK_TAU"  # N m, the roll torque
    # a job's progress, once a second beside the statistics (docs/jobs.md)
    JOB_STATE = "LNK_JSTATE"  # a JobState
    JOB_DONE = "LNK_JDONE"  # stops done
    JOB_STOPS = "LNK_JSTOPS"  # stops in the job
    JOB_COVERED = "LNK_JCOV"  # deg of the pipe the job's moves have swept so far
# (+ COMPANION_VALUE_PREFIX + accounting.InputCounts.named_values: datagrams dropped)


class EstimateValue(StrEnum):
    """The on-line identification's NAMED_VALUE_FLOATs (adaptation.py): once a second to
    every link beside CompanionValue, only while the configuration adapts
    (adaptive.online). The parameters are those flown with: the estimate where trusted,
    the configured value elsewhere."""

    MGR = "LNK_EMGR"  # N m, gravity torque coefficient m g r
    COM = "LNK_ECOM"  # deg, the centre of mass's offset from the vehicle's axis
    FRICTION = "LNK_EFRI"  # m, Coulomb friction arm mu r_pipe
    VISCOUS = "LNK_EVIS"  # N m s/rad
    TRUSTED = "LNK_ETRU"  # bit i set: identify.PARAMETERS[i] is trusted
    GRAVITY = "LNK_EGC"  # 1: the estimated gravity is cancelled, 0: the configured law
    SAMPLES = "LNK_ESMP"  # samples the estimator used since its reset
    REJECTED = "LNK_EREJ"  # samples it refused (non-finite, saturated, a glitch)
