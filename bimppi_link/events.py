"""What the inspection loop tells its shell, and why a request was refused: typed, so that
nothing is ever parsed out of a string for its meaning.

The mode machine (modes.py) and the inspection loop (inspection_loop.py) return these; the
companion's shell (link/node.py) turns each into I/O: a DO_SET_MODE, a STATUSTEXT, a write
of the resume file, a log line. One frozen dataclass per kind of event.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import TYPE_CHECKING

from .protocol import MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_TEMPORARILY_REJECTED

if TYPE_CHECKING:  # plans.py raises with a Guard: only the annotations need these
    from .angle import Verdict
    from .gcs.coverage import StopRecord
    from .plans import Plan
    from .supervisor import Escalation


class Guard(StrEnum):
    """The check a refused request failed. The value is the word the refusal's STATUSTEXT
    starts its reason with ("PLAN_START refused: static: ...")."""

    # the request's own arguments
    MODE = "mode"  # DO_SET_MODE target unknown
    KIND = "kind"  # plan kind unknown
    RATE = "rate"
    DIRECTION = "direction"
    TARGET = "target"  # goto target angle
    START = "start"  # the plan does not start where the vehicle is
    # the machine's state
    BUSY = "busy"  # a transition is in progress: retry later
    STOPPED = "stopped"  # the stream is stopped (supervisor): goto first
    STATE = "state"  # not in the state the request needs
    ROUTE = "route"  # N <-> R goes through I
    PLAN = "plan"  # a plan runs (or none does, for an abort)
    # the vehicle and the autopilot
    FRESH = "fresh"
    ARMED = "armed"
    STATIC = "static"
    CONTACT = "contact"  # not on the pipe at the landing position
    END = "end"  # not at the position the target regime is left from
    COLLECTIVE = "collective"
    PUSH = "push"
    ENVELOPE = "envelope"  # the motors cannot fly the plan's profile at some angle
    AUTOPILOT = "autopilot"
    ECHO = "echo"  # no echo from the autopilot yet, so no contract version: it comes
    CONTRACT = "contract"  # the autopilot's contract version is not this companion's
    # jobs (docs/jobs.md): the checks of job_plan.check_job, and the job's own state
    KEEP_OUT = "keep-out"  # a move enters a keep-out sector (or its clearance)
    HOLD = "hold"  # a stop the controller cannot hold against gravity
    JOB = "job"  # no job loaded, a job runs (a load is refused while it does), bad control
    PIPE = "pipe"  # the job's pipe does not fit the vehicle (its gear height)
    ESTIMATE = "estimate"  # the configuration identifies nothing on line: nothing to reset


@dataclass(frozen=True, slots=True)
class Decision:
    """The answer to one ground-station request."""

    result: int  # MAV_RESULT_*
    guard: Guard | None = None  # None when accepted
    why: str = ""  # human words, "" when accepted

    @property
    def accepted(self) -> bool:
        return self.result == MAV_RESULT_ACCEPTED

    @property
    def reason(self) -> str:
        """"<guard>: <why>", the text the refusal's STATUSTEXT carries; "" when accepted."""
        return "" if self.guard is None else f"{self.guard.value}: {self.why}"


ACCEPTED = Decision(MAV_RESULT_ACCEPTED)


def deny(guard: Guard, why: str) -> Decision:
    return Decision(MAV_RESULT_DENIED, guard, why)


def busy(why: str) -> Decision:
    return Decision(MAV_RESULT_TEMPORARILY_REJECTED, Guard.BUSY, why)


# The refusal STATUSTEXT, written and read here only: "<COMMAND> refused: <guard>: <why>"
# ("<COMMAND> busy: busy: <why>" for Guard.BUSY). The guard is the Guard's value at a fixed
# place, so a ground station can act on it without reading the human part.
def refusal_text(command_name: str, decision: Decision) -> str:
    what = "busy" if decision.guard is Guard.BUSY else "refused"
    return f"{command_name} {what}: {decision.reason}"


def guard_of_refusal(text: str) -> Guard | None:
    """The Guard a refusal STATUSTEXT (`refusal_text`) names; None for any other text,
    including the shell's own refusals (signing, sysid, unsupported)."""
    parts = text.split(": ", 2)
    if len(parts) < 3 or not parts[0].endswith((" refused", " busy")):
        return None
    try:
        return Guard(parts[1])
    except ValueError:
        return None


# --- events of the mode machine -----------------------------------------------------------
@dataclass(frozen=True, slots=True)
class CommandMode:
    """Ask the autopilot for this HEARTBEAT custom_mode (MAV_CMD_DO_SET_MODE)."""

    mode: int


@dataclass(frozen=True, slots=True)
class Say:
    """A STATUSTEXT to every link (and the log)."""

    severity: int  # MAV_SEVERITY_*
    text: str


@dataclass(frozen=True, slots=True)
class PersistPlan:
    """What a restarted companion should resume: `plan`, or nothing (None: the plan ended,
    was aborted or stopped)."""

    plan: Plan | None


class StartTorque(Enum):
    """Where a controller reset starts its torque from."""

    ZERO = "zero"  # the autopilot's hand-over applies no differential (entry)
    HOLD_ANGLE = "hold angle"  # what holds the vehicle at its current angle (the model's)


@dataclass(frozen=True, slots=True)
class ResetController:
    """Re-synchronise the controller bumplessly: the frames before were not applied as sent
    (HOLD, a restart, the entry). Consumed by the inspection loop, never by the shell."""

    start: StartTorque


@dataclass(frozen=True, slots=True)
class TriggerPayload:
    """A job's dwell stop is held: trigger the payload (camera, relay or servo) for `stop`;
    `sequence` numbers the capture (MAV_CMD_IMAGE_START_CAPTURE param4)."""

    stop: int
    sequence: int


@dataclass(frozen=True, slots=True)
class StopRecorded:
    """A job's stop is done: its record (the payload answered, or did not in time), to be
    appended to the stops CSV. `done` of `total` stops are done now."""

    record: StopRecord
    done: int
    total: int


@dataclass(frozen=True, slots=True)
class PersistJob:
    """The job, its state or its stops done changed: rewrite the resume file."""


MachineEvent = CommandMode | Say | PersistPlan | ResetController | TriggerPayload \
    | StopRecorded | PersistJob


# --- events of the inspection loop (beside the machine's) ---------------------------------
@dataclass(frozen=True, slots=True)
class AutopilotRebooted:
    """The autopilot's time went back: it restarted. The shell asks for the streams again."""

    last_boot_ms: int | None
    boot_ms: int


@dataclass(frozen=True, slots=True)
class AngleReanchored:
    """The angle tracker placed the turn again after a gap in the samples (GAP; REACQUIRED
    is announced by a Say)."""

    verdict: Verdict
    gap_ms: int
    angle: float  # rad, unwrapped


@dataclass(frozen=True, slots=True)
class SampleRefused:
    """A sample gave no frame: not finite or impossible (INVALID), or it disagreed with the
    gyro (GLITCH). `run` counts the refused samples in a row of that kind."""

    verdict: Verdict
    roll: float
    rate: float
    angle: float  # rad, the last accepted angle
    run: int


@dataclass(frozen=True, slots=True)
class SamplesValidAgain:
    """A valid sample after `invalid` invalid ones."""

    invalid: int


@dataclass(frozen=True, slots=True)
class Escalated:
    """The supervisor raised (or cleared) an action; the machine has applied it."""

    escalation: Escalation


@dataclass(frozen=True, slots=True)
class PersistEstimate:
    """The learned estimate was reset: rewrite the resume file (learned.py)."""


LoopEvent = MachineEvent | AutopilotRebooted | AngleReanchored | SampleRefused \
    | SamplesValidAgain | Escalated | PersistEstimate
