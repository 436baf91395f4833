"""GCS -> companion commands as pure data: argument checks, COMMAND_LONG encoding, and the
interpretation of the COMMAND_ACK (plus the STATUSTEXT that explains a refusal).

No socket here: the CLI, the MAVProxy module and the tests share these functions.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum

from ..protocol import (
    ARM_DISARM_FORCE,
    AUTOPILOT_COMPID,
    COMPANION_COMPID,
    GOTO_SHORTEST,
    INSPECTION_PLANS,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_ESTIMATE_RESET,
    MAV_CMD_JOB_CONTROL,
    MAV_CMD_JOB_START,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_GOTO,
    MAV_CMD_PLAN_START,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_WARNING,
    PLAN_NAMES,
    JobControl,
    PlanKind,
    Regime,
)

MAV_RESULT_IN_PROGRESS = 5  # MAVLink common: a final ACK will follow


class ExitCode(IntEnum):
    """Exit status of `bimppi gcs mode|inspect|abort` (docs/gcs.md lists them)."""

    ACCEPTED = 0
    ERROR = 1  # unexpected local failure (cannot read a file, ...)
    USAGE = 2  # refused locally before anything was sent (bad argument)
    DENIED = 3  # the companion refused: a guard failed (reason printed)
    BUSY = 4  # TEMPORARILY_REJECTED: try again later
    FAILED = 5  # UNSUPPORTED, FAILED or any other result
    TIMEOUT = 6  # no COMMAND_ACK in time
    NO_COMPANION = 7  # no HEARTBEAT in time from the companion (191), or the autopilot (1)
    # for arm/disarm


RESULT_NAMES = {
    MAV_RESULT_ACCEPTED: "ACCEPTED",
    MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    MAV_RESULT_DENIED: "DENIED",
    MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    MAV_RESULT_FAILED: "FAILED",
    MAV_RESULT_IN_PROGRESS: "IN_PROGRESS",
    6: "CANCELLED",
}


class ArgumentError(ValueError):
    """A command argument was refused locally; the message says which and why."""


# --- argument parsing -----------------------------------------------------------------------
_REGIME_WORDS = {
    "n": Regime.N, "normal": Regime.N,
    "r": Regime.R, "reverse": Regime.R,
    "i": Regime.I, "inspect": Regime.I, "inspection": Regime.I,
}


def parse_regime(text: str) -> Regime:
    try:
        return _REGIME_WORDS[text.strip().lower()]
    except KeyError:
        raise ArgumentError(f"mode: expected N, R or I, got {text!r}") from None


def parse_plan_kind(text: str) -> PlanKind:
    wanted = text.strip().lower().replace("_", "-")
    for kind in INSPECTION_PLANS:
        if wanted == PLAN_NAMES[kind]:
            return kind
    names = ", ".join(PLAN_NAMES[k] for k in INSPECTION_PLANS)
    raise ArgumentError(f"plan: expected one of {names}, got {text!r}")


def parse_rate(value: str | float, max_rate_deg_s: float | None = None) -> float:
    try:
        rate = float(value)
    except (TypeError, ValueError):
        raise ArgumentError(f"--rate: expected a number of deg/s, got {value!r}") from None
    if not math.isfinite(rate) or rate <= 0:
        raise ArgumentError(f"--rate: must be a finite number > 0 deg/s, got {value!r}")
    if max_rate_deg_s is not None and rate > max_rate_deg_s:
        raise ArgumentError(f"--rate: {rate:g} deg/s exceeds the maximum "
                            f"{max_rate_deg_s:g} deg/s")
    return rate


# `home` words -> the target angle on the pipe (deg); "nearest" is resolved by the companion's
# shorter way from the vehicle's angle, so the GCS needs no attitude of its own.
HOME_TARGETS = {"top": 0.0, "bottom": 180.0}


def parse_angle(value: str | float) -> float:
    try:
        angle = float(value)
    except (TypeError, ValueError):
        raise ArgumentError(f"angle: expected a number of degrees, got {value!r}") from None
    if not math.isfinite(angle) or not -360.0 <= angle <= 360.0:
        raise ArgumentError(f"angle: must be in [-360, 360] deg, got {value!r}")
    return angle


def parse_goto_direction(value: str | int | float) -> int:
    """+1, -1, or 0 / 'shortest' for the shorter way."""
    if str(value).strip().lower() in ("0", "0.0", "shortest", "short"):
        return GOTO_SHORTEST
    try:
        return parse_direction(value)
    except ArgumentError:
        raise ArgumentError(f"--direction: expected +1, -1 or shortest, got {value!r}") \
            from None


def parse_direction(value: str | int | float) -> int:
    text = str(value).strip()
    if text in ("+1", "1", "+", "1.0", "+1.0"):
        return 1
    if text in ("-1", "-", "-1.0"):
        return -1
    raise ArgumentError(f"--direction: expected +1 or -1, got {value!r}")


# --- encoding -------------------------------------------------------------------------------
COMPONENT_NAMES = {COMPANION_COMPID: "companion", AUTOPILOT_COMPID: "autopilot"}


@dataclass(frozen=True)
class Command:
    """One COMMAND_LONG: what to send, to which component of the vehicle (the companion,
    or the autopilot for arm/disarm), how to name it to a person, and what to suggest
    when it is refused."""

    label: str
    command: int
    params: tuple[float, float, float, float, float, float, float]
    target_compid: int = COMPANION_COMPID
    refusal_hint: str | None = None

    @property
    def target_name(self) -> str:
        return COMPONENT_NAMES.get(self.target_compid, f"component {self.target_compid}")


def _params(*values: float) -> tuple[float, float, float, float, float, float, float]:
    padded = [float(v) for v in values] + [0.0] * (7 - len(values))
    return (padded[0], padded[1], padded[2], padded[3], padded[4], padded[5], padded[6])


def mode_command(regime: Regime) -> Command:
    return Command(f"mode {regime.name}", MAV_CMD_DO_SET_MODE,
                   _params(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(regime)))


def plan_command(kind: PlanKind, rate_deg_s: float, direction: int) -> Command:
    rate = parse_rate(rate_deg_s)
    direction = parse_direction(direction)
    return Command(f"inspect {PLAN_NAMES[kind]} {rate:g} deg/s direction {direction:+d}",
                   MAV_CMD_PLAN_START, _params(int(kind), rate, direction))


def arm_command(force: bool = False) -> Command:
    """Arm the autopilot; `force` skips its pre-arm checks (ArduPilot's 21196)."""
    return Command("arm" + (" (forced)" if force else ""), MAV_CMD_COMPONENT_ARM_DISARM,
                   _params(1, ARM_DISARM_FORCE if force else 0), AUTOPILOT_COMPID)


def disarm_command(force: bool = False) -> Command:
    """Disarm the autopilot. ArduPilot refuses a plain disarm in flight; `force` (21196)
    stops the motors wherever the vehicle is, as a ground station's confirmed disarm."""
    return Command("disarm" + (" (forced)" if force else ""), MAV_CMD_COMPONENT_ARM_DISARM,
                   _params(0, ARM_DISARM_FORCE if force else 0), AUTOPILOT_COMPID,
                   None if force else "if it is flying and must stop anyway: disarm --force "
                                      "(the motors stop at once)")


def abort_command() -> Command:
    return Command("abort", MAV_CMD_PLAN_ABORT, _params())


def goto_command(angle_deg: float, rate_deg_s: float,
                 direction: int | str = GOTO_SHORTEST) -> Command:
    angle = parse_angle(angle_deg)
    rate = parse_rate(rate_deg_s)
    d = parse_goto_direction(direction)
    way = "the shorter way" if d == GOTO_SHORTEST else f"direction {d:+d}"
    return Command(f"goto {angle:g} deg at {rate:g} deg/s {way}", MAV_CMD_PLAN_GOTO,
                   _params(angle, rate, d))


def home_command(where: str, rate_deg_s: float) -> Command:
    """`home top|bottom`: goto that landing position the shorter way."""
    try:
        angle = HOME_TARGETS[where.strip().lower()]
    except KeyError:
        raise ArgumentError(f"home: expected top or bottom, got {where!r}") from None
    cmd = goto_command(angle, rate_deg_s)
    return Command(f"home {where.strip().lower()} at {cmd.params[1]:g} deg/s", cmd.command,
                   cmd.params)


JOB_ACTIONS = ("start", *(c.name.lower() for c in JobControl))  # start pause resume abort


def job_command(action: str) -> Command:
    """`job start|pause|resume|abort`: the loaded job, on the companion."""
    word = action.strip().lower()
    if word == "start":
        return Command("job start", MAV_CMD_JOB_START, _params())
    try:
        control = JobControl[word.upper()]
    except KeyError:
        raise ArgumentError(f"job: expected load, status, {', '.join(JOB_ACTIONS)}, got "
                            f"{action!r}") from None
    return Command(f"job {word}", MAV_CMD_JOB_CONTROL, _params(int(control)))


ESTIMATE_ACTIONS = ("reset",)


def estimate_command(action: str) -> Command:
    """`estimate reset`: the companion forgets the load it learned (a payload or pipe
    change) and flies the configured model until it has learned the new one."""
    if action.strip().lower() != "reset":
        raise ArgumentError(f"estimate: expected {'|'.join(ESTIMATE_ACTIONS)}, got "
                            f"{action!r}")
    return Command("estimate reset", MAV_CMD_ESTIMATE_RESET, _params())


def _options(rest: list[str], usage: str) -> dict[str, str]:
    """`--key value` / `--key=value` pairs of the word form (MAVProxy)."""
    out: dict[str, str] = {}
    i = 0
    while i < len(rest):
        key = rest[i]
        if "=" in key:
            key, value = key.split("=", 1)
            i += 1
        elif i + 1 < len(rest):
            value = rest[i + 1]
            i += 2
        else:
            raise ArgumentError(f"{key}: missing value; {usage}")
        out[key.lstrip("-")] = value
    return out


def command_from_words(words: Sequence[str]) -> Command:
    """`mode I`, `inspect full --rate 6 [--direction -1]`, `goto 90 --rate 6`,
    `home top --rate 6`, `abort`, `arm [force]`, `disarm [force]`,
    `job start|pause|resume|abort`, `estimate reset` -> Command.

    The word form shared by the MAVProxy module; the CLI uses argparse and the same parsers.
    """
    if not words:
        raise ArgumentError("expected mode, inspect, goto, home, abort, arm, disarm, job or "
                            "estimate")
    verb, rest = words[0].lower(), list(words[1:])
    if verb == "mode":
        if len(rest) != 1:
            raise ArgumentError("usage: mode N|R|I")
        return mode_command(parse_regime(rest[0]))
    if verb == "abort":
        if rest:
            raise ArgumentError("usage: abort (no arguments)")
        return abort_command()
    if verb == "job":
        if len(rest) != 1:
            raise ArgumentError(f"usage: job {'|'.join(JOB_ACTIONS)}")
        return job_command(rest[0])
    if verb == "estimate":
        if len(rest) != 1:
            raise ArgumentError(f"usage: estimate {'|'.join(ESTIMATE_ACTIONS)}")
        return estimate_command(rest[0])
    if verb in ("arm", "disarm"):
        if rest not in ([], ["force"], ["--force"]):
            raise ArgumentError(f"usage: {verb} [force]")
        return (arm_command if verb == "arm" else disarm_command)(bool(rest))
    if verb in ("inspect", "goto", "home"):
        usage = {"inspect": "usage: inspect full|top-bottom|bottom-top --rate DEG_S "
                            "[--direction +1|-1]",
                 "goto": "usage: goto ANGLE_DEG --rate DEG_S [--direction +1|-1|shortest]",
                 "home": "usage: home top|bottom --rate DEG_S"}[verb]
        if not rest:
            raise ArgumentError(usage)
        options = _options(rest[1:], usage)
        unknown = set(options) - {"rate", "direction", "dir"}
        if unknown or (verb == "home" and {"direction", "dir"} & set(options)):
            bad = sorted(unknown or {"direction"})[0]
            raise ArgumentError(f"unknown option {'--' + bad!r}; {usage}")
        if "rate" not in options:
            raise ArgumentError(f"--rate is required; {usage}")
        rate = parse_rate(options["rate"])
        direction = options.get("direction", options.get("dir"))
        if verb == "inspect":
            return plan_command(parse_plan_kind(rest[0]), rate,
                                parse_direction(direction) if direction is not None else 1)
        if verb == "goto":
            return goto_command(parse_angle(rest[0]), rate,
                                direction if direction is not None else GOTO_SHORTEST)
        return home_command(rest[0], rate)
    raise ArgumentError(f"unknown command {verb!r}: expected mode, inspect, goto, home, "
                        "abort, arm, disarm or job")


# --- acknowledgement ------------------------------------------------------------------------
@dataclass(frozen=True)
class Text:
    """A STATUSTEXT as the GCS saw it: when, from which component, how severe."""

    t: float
    compid: int
    severity: int
    text: str


@dataclass(frozen=True)
class Verdict:
    exit_code: ExitCode
    result: int | None  # MAV_RESULT, None when no ACK arrived
    reason: str | None
    summary: str  # one line for a person


def pick_reason(texts: Iterable[Text], compid: int) -> str | None:
    """The STATUSTEXT that explains a refusal: the first WARNING-or-worse text from `compid`
    (the companion says why it refused at that severity; its INFO texts are progress
    reports, never reasons). None if there is none yet."""
    for t in texts:
        if t.compid == compid and t.severity <= MAV_SEVERITY_WARNING:
            return t.text
    return None


def interpret_ack(command: Command, result: int | None, reason: str | None) -> Verdict:
    """What the ACK (or its absence) means for the operator and the exit status."""
    if result is None:
        return Verdict(ExitCode.TIMEOUT, None, None,
                       f"{command.label}: no COMMAND_ACK from the {command.target_name} "
                       "(timeout)")
    name = RESULT_NAMES.get(result, f"result {result}")
    if result == MAV_RESULT_ACCEPTED:
        return Verdict(ExitCode.ACCEPTED, result, reason, f"{command.label}: ACCEPTED")
    code = {MAV_RESULT_DENIED: ExitCode.DENIED,
            MAV_RESULT_TEMPORARILY_REJECTED: ExitCode.BUSY}.get(result, ExitCode.FAILED)
    because = f": {reason}" if reason else " (no reason given)"
    hint = f"; {command.refusal_hint}" if command.refusal_hint else ""
    return Verdict(code, result, reason, f"{command.label}: {name}{because}{hint}")


# --- STATUSTEXT reassembly ------------------------------------------------------------------
STATUSTEXT_CHUNK = 50


class TextAssembler:
    """MAVLink 2 long STATUSTEXT: chunks share a non-zero `id` and count up in `chunk_seq`;
    the text ends with a chunk shorter than 50 bytes. `push` returns the whole text when
    it is complete (a lone chunk with id 0 is complete at once), else None."""

    def __init__(self, max_pending: int = 16) -> None:
        self.pending: dict[tuple[int, int, int], list[bytes]] = {}
        self.max_pending = max_pending

    def push(self, sysid: int, compid: int, raw: bytes | str, text_id: int = 0,
             chunk_seq: int = 0) -> str | None:
        data = raw.encode("utf-8", "replace") if isinstance(raw, str) else bytes(raw)
        end = data.find(b"\x00")
        last = end >= 0 or len(data) < STATUSTEXT_CHUNK
        data = data[:end] if end >= 0 else data
        if not text_id:
            return data.decode("utf-8", "replace").strip()
        key = (sysid, compid, text_id)
        parts = self.pending.setdefault(key, [])
        if chunk_seq != len(parts):  # lost or out-of-order chunk: restart at this one
            parts.clear()
            if chunk_seq != 0:
                parts.append(b"...")
        parts.append(data)
        if len(self.pending) > self.max_pending:
            self.pending.pop(next(iter(self.pending)))
        if not last:
            return None
        self.pending.pop(key, None)
        return b"".join(parts).decode("utf-8", "replace").strip()

    def push_msg(self, msg: object) -> str | None:
        m: object = msg
        return self.push(m.get_srcSystem(), m.get_srcComponent(),  # type: ignore[attr-defined]
                         _raw_text(m.text), int(getattr(m, "id", 0) or 0),  # type: ignore
                         int(getattr(m, "chunk_seq", 0) or 0))


def _raw_text(text: object) -> bytes:
    if isinstance(text, bytes | bytearray):
        return bytes(text)
    return str(text).encode("utf-8", "replace")
