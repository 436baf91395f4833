"""The patched firmware's parameters in the SITL vehicle (pure, no I/O): the store behind
PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET / PARAM_VALUE.

What is in it, as on the patched ArduCopter loaded with the frame's file:
- the parameters the patch series adds (MOT_BIDIR, INSP_TMO_MS, INSP_LOG, INSP_CMP_SYSID,
  INSP_CMP_COMPID, INSP_PUSH) with the patch's defaults, ranges and types;
- every parameter of firmware_patch/params/bimppi.parm with its value there (frame, motor
  outputs, stream rates, flight modes, failsafes), typed as in ArduCopter;
- SYSID_THISMAV; the SITL's own configuration (`autopilot.*`) has the last word on the
  values it also sets (sysid, INSP_TMO_MS, INSP_PUSH, INSP_CMP_*).

Behaviour as the firmware's: PARAM_SET stores the value rounded to the parameter's type
and clamped to that type's limits only (ArduPilot does not enforce @Range on a set), and
answers with PARAM_VALUE; an unknown name or a non-finite value is ignored. Where the patch
enforces a range it does so on use: INSP_TMO_MS works clamped to 20..1000 ms whatever is
stored. MOT_BIDIR is latched at boot (@RebootRequired): a changed value does not take
effect, and the arming check refuses with "MOT_BIDIR changed, reboot required" until the
value is back (the SITL has no reboot).

Live in the SITL: INSP_TMO_MS (the HOLD timeout), INSP_CMP_SYSID/COMPID (who may drive the
motors), INSP_PUSH (HOLD's least push), MOT_BIDIR (the arming check) and the GCS and battery
failsafes' (FAILSAFE_PARAMS, with ArduCopter's defaults, SIM_BATT_VOLTAGE the simulated
battery's voltage as in ArduPilot's SITL). The others are stored and reported only (the
SITL has fixed outputs, its own rates and FS_THR_ENABLE 3's radio failsafe built in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from bimppi_link.protocol import (
    COMPANION_COMPID,
    INSP_PUSH_DEFAULT,
    INSP_TMO_MS_DEFAULT,
    INSP_TMO_MS_RANGE,
)

from .failsafes import FailsafeSettings

# MAV_PARAM_TYPE
INT8, INT16, INT32, REAL32 = 2, 4, 6, 9
TYPE_LIMITS = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-2**31, 2**31 - 1)}
TYPE_NAMES = {INT8: "INT8", INT16: "INT16", INT32: "INT32", REAL32: "REAL32"}
PARAM_ID_LEN = 16  # PARAM_VALUE.param_id: at most 16 chars, not terminated when 16

FRAME_FILE = Path(__file__).resolve().parents[1] / "firmware_patch" / "params" / "bimppi.parm"


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its MAVLink type, its default before the frame's file, and the
    range the firmware documents (@Range; None = none or a list of @Values)."""

    name: str
    type: int
    default: float
    range: tuple[float, float] | None = None
    reboot_required: bool = False


# The patch series' own parameters (patches 0001 and 0003).
PATCH_PARAMS = (
    ParamSpec("MOT_BIDIR", INT8, 0, (0, 1), reboot_required=True),
    ParamSpec("INSP_TMO_MS", INT16, INSP_TMO_MS_DEFAULT, INSP_TMO_MS_RANGE),
    ParamSpec("INSP_LOG", INT8, 1, (0, 1)),
    ParamSpec("INSP_CMP_SYSID", INT16, 0, (0, 255)),
    ParamSpec("INSP_CMP_COMPID", INT16, COMPANION_COMPID, (1, 255)),
    ParamSpec("INSP_PUSH", REAL32, INSP_PUSH_DEFAULT, (0.0, 1.0)),
)

# The stock parameters the SITL's GCS and battery failsafes read: always there, at
# ArduCopter's defaults (sitl/failsafes.py) unless the frame's file sets them.
_FS = FailsafeSettings()
FAILSAFE_PARAMS = (
    ParamSpec("FS_GCS_ENABLE", INT8, _FS.gcs_enable),
    ParamSpec("FS_GCS_TIMEOUT", REAL32, _FS.gcs_timeout_s, (2, 120)),
    ParamSpec("FS_OPTIONS", INT32, _FS.options),
    ParamSpec("BATT_LOW_VOLT", REAL32, _FS.low_volt),
    ParamSpec("BATT_CRT_VOLT", REAL32, _FS.critical_volt),
    ParamSpec("BATT_LOW_TIMER", INT8, _FS.low_timer_s, (0, 120)),
    ParamSpec("BATT_FS_LOW_ACT", INT8, _FS.low_action),
    ParamSpec("BATT_FS_CRT_ACT", INT8, _FS.critical_action),
    ParamSpec("SIM_BATT_VOLTAGE", REAL32, _FS.sim_voltage),
)

# ArduCopter's types for the other stock parameters the frame's file sets (and
# SYSID_THISMAV); every name in that file must be here or above (tests/sitl/test_params.py
# checks it).
_STOCK_INT8 = ("FRAME_CLASS", "FRAME_TYPE", "MOT_PWM_TYPE", "MOT_SAFE_DISARM", "FLTMODE_CH",
               "FLTMODE1", "FLTMODE2", "FLTMODE3", "FLTMODE4", "FLTMODE5", "FLTMODE6",
               "FS_THR_ENABLE", "FS_CRASH_CHECK", "DISARM_DELAY")
_STOCK_INT16 = ("SYSID_THISMAV", "MOT_PWM_MIN", "MOT_PWM_MAX", "FS_THR_VALUE",
                "SCHED_LOOP_RATE", "MAV1_EXTRA1", "MAV1_RC_CHAN", "MAV2_EXTRA1",
                "MAV2_RC_CHAN", "MAV3_EXTRA1", "MAV3_RC_CHAN",
                *(f"SERVO{i}_{k}" for i in range(1, 5)
                  for k in ("FUNCTION", "MIN", "MAX", "TRIM")))
_STOCK_INT32 = ("ARMING_CHECK",)
_STOCK_REAL32 = ("MOT_SPIN_ARM", "MOT_SPIN_MIN", "MOT_SPIN_MAX", "ATC_RAT_RLL_IMAX")
STOCK_TYPES: dict[str, int] = {
    **dict.fromkeys(_STOCK_INT8, INT8), **dict.fromkeys(_STOCK_INT16, INT16),
    **dict.fromkeys(_STOCK_INT32, INT32), **dict.fromkeys(_STOCK_REAL32, REAL32)}


class ParamFileError(ValueError):
    """A line of a .parm file that is not `NAME VALUE [# comment]`."""


def read_parm(text: str, source: str = "parameter file") -> dict[str, float]:
    """`NAME VALUE` lines (comments after #, blank lines), as MAVProxy's `param load`."""
    out: dict[str, float] = {}
    for n, line in enumerate(text.splitlines(), 1):
        words = line.split("#", 1)[0].replace(",", " ").split()
        if not words:
            continue
        if len(words) != 2:
            raise ParamFileError(f"{source}:{n}: expected NAME VALUE, got {line.strip()!r}")
        try:
            out[words[0]] = float(words[1])
        except ValueError:
            raise ParamFileError(f"{source}:{n}: {words[0]}: not a number: "
                                 f"{words[1]!r}") from None
    return out


def stored_value(ptype: int, value: float) -> float:
    """What the firmware stores for a PARAM_SET of `value` (AP_Param::set_float): a float
    as is; an integer rounded toward zero after a 0.01 nudge and clamped to its type."""
    if ptype == REAL32:
        return value
    nudge = 0.01 if value >= 0 else -0.01
    lo, hi = TYPE_LIMITS[ptype]
    return float(int(min(max(value + nudge, lo), hi)))


def effective_timeout_ms(stored: float) -> int:
    """INSP_TMO_MS as the patch uses it: constrained to its range on every read."""
    lo, hi = INSP_TMO_MS_RANGE
    return int(min(max(stored, lo), hi))


class ParamStore:
    """The parameters of one vehicle, in the order PARAM_REQUEST_LIST reports them."""

    def __init__(self, specs: list[ParamSpec], values: dict[str, float]) -> None:
        self.specs = {s.name: s for s in specs}
        self.names = list(self.specs)  # index order
        self.values = {name: stored_value(self.specs[name].type, values[name])
                       for name in self.names}
        self.boot_values = dict(self.values)  # what @RebootRequired parameters latched

    @classmethod
    def boot(cls, autopilot: Any, frame_values: dict[str, float]) -> ParamStore:
        """The store at boot: patch defaults, then the frame's values, then what the SITL's
        configuration `autopilot` (sitl.config.AutopilotConfig) sets."""
        defaulted = (*PATCH_PARAMS, *FAILSAFE_PARAMS)
        unknown = sorted(set(frame_values) - set(STOCK_TYPES) - {s.name for s in defaulted})
        if unknown:
            raise ParamFileError(f"parameters with no known type: {', '.join(unknown)}")
        specs = list(defaulted)  # ... then the stock ones the file sets (no defaults here)
        specs += [ParamSpec(name, STOCK_TYPES[name], 0.0) for name in STOCK_TYPES
                  if name in frame_values or name == "SYSID_THISMAV"]
        values = {s.name: float(s.default) for s in specs}
        values.update(frame_values)
        values.update({"SYSID_THISMAV": autopilot.sysid, "INSP_TMO_MS": autopilot.insp_tmo_ms,
                       "INSP_PUSH": autopilot.insp_push,
                       "INSP_CMP_SYSID": autopilot.companion_sysid,
                       "INSP_CMP_COMPID": autopilot.companion_compid})
        return cls(specs, values)

    @classmethod
    def boot_with_frame_file(cls, autopilot: Any, path: Path | None = None) -> ParamStore:
        """As `boot`, reading the frame's file (default FRAME_FILE) if this checkout has it
        (an installed package may not: then the patch's defaults and the SITL
        configuration only)."""
        path = FRAME_FILE if path is None else path
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return cls.boot(autopilot, {})
        return cls.boot(autopilot, read_parm(text, str(path)))

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int | None:
        try:
            return self.names.index(name)
        except ValueError:
            return None

    def get(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value: float) -> bool:
        """PARAM_SET: False (nothing changes, no answer) for an unknown name or a
        non-finite value."""
        spec = self.specs.get(name)
        if spec is None or not math.isfinite(value):
            return False
        self.values[name] = stored_value(spec.type, value)
        return True

    def prearm_failure(self) -> str | None:
        """The arming check of patch 0001 (None: passes)."""
        if (self.values["MOT_BIDIR"] != 0) != (self.boot_values["MOT_BIDIR"] != 0):
            return "MOT_BIDIR changed, reboot required"
        return None

    def apply_to(self, ap: Any) -> None:
        """Make the live parameters take effect in the emulated autopilot
        (sitl.autopilot.Autopilot): its stream's timeout and companion, HOLD's push, the
        failsafes' settings."""
        ap.stream.timeout_us = effective_timeout_ms(self.values["INSP_TMO_MS"]) * 1000
        ap.stream.companion = (int(self.values["INSP_CMP_SYSID"]) or ap.sysid,
                               int(self.values["INSP_CMP_COMPID"]))
        push = min(max(self.values["INSP_PUSH"], 0.0), 1.0)
        if push != ap.cfg.insp_push:
            ap.cfg = replace(ap.cfg, insp_push=push)
        v = self.values
        ap.failsafe_settings = FailsafeSettings(
            gcs_enable=int(v["FS_GCS_ENABLE"]), gcs_timeout_s=v["FS_GCS_TIMEOUT"],
            options=int(v["FS_OPTIONS"]), sim_voltage=v["SIM_BATT_VOLTAGE"],
            low_volt=v["BATT_LOW_VOLT"], critical_volt=v["BATT_CRT_VOLT"],
            low_timer_s=int(v["BATT_LOW_TIMER"]), low_action=int(v["BATT_FS_LOW_ACT"]),
            critical_action=int(v["BATT_FS_CRT_ACT"]))


def param_id(raw: Any) -> str:
    """PARAM_REQUEST_READ / PARAM_SET param_id as text (NUL-padded, maybe 16 chars)."""
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
