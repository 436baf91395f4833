"""`bimppi demo`: a whole inspection on a simulated vehicle, from a fresh machine.

Starts the SITL vehicle and the companion as processes and acts as the ground station on
the end-to-end harness (harness.py): arms, asks the companion for I, starts the plan, waits
for completion, asks for N (or R); then reads the companion's per-sample log and the SITL's
truth log for the tracking figures (run_metrics.py, sitl/truthlog.py), judges the run and
writes the figures (gcs/plots.py). This module only puts those together.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl.truthlog import hold_times, last_contact, truth_summary

from .demo_scenario import scenario_yaml
from .gcs.commands import abort_command, plan_command
from .gcs.plots import Mark, PlotUnavailableError, fig10, fig11, samples_from_columns
from .harness import AUTOPILOT, NODE, Session, echo_print
from .protocol import (
    INSPECTION_PLANS,
    MAV_RESULT_ACCEPTED,
    NV_FRAMES,
    PLAN_NAMES,
    TEXT_STREAM_LOST,
    PlanKind,
    Regime,
)
from .run_metrics import (
    crossings_per_output,
    frames_from_stats,
    read_all_samples,
    tracking_metrics,
)

PLAN_KINDS = {PLAN_NAMES[kind]: kind for kind in INSPECTION_PLANS}
DEFAULT_SPEEDUP = 2.0  # SITL speedup: 50 ms of host stall before a HOLD
# The command line's default pacing: lock-step (the README's first command must not fail
# because the host is busy); --wall-clock shows the real-time behaviour.
DEFAULT_LOCKSTEP_S = 1.0
PLAN_SWEEP_DEG = {PlanKind.FULL_PERIMETER: 360.0, PlanKind.TOP_TO_BOTTOM: 180.0,
                  PlanKind.BOTTOM_TO_TOP: 180.0}
PLAN_END_SLACK_S = 10.0  # simulated seconds beyond the sweep before a plan has failed
CONTACT_POLL_S = 0.1

# --- the verdict --------------------------------------------------------------------------
DEFAULT_ERROR_BOUND_DEG = 3.0
# Why a run failed, in the order they are reported (the JSON's "failures" holds the codes).
FAILURE_REASONS = {
    "not_completed": "the operation did not complete",
    "contact_lost": "the vehicle lost contact with the pipe while in INSPECT",
    "contact_unknown": "no SITL truth log to tell whether contact was kept",
    "error_bound": "max |e| passed its bound",
    "autopilot_held": "the autopilot went to HOLD (our actuator stream was lost)",
}


@dataclass(frozen=True)
class Outcome:
    failures: tuple[str, ...]  # codes from FAILURE_REASONS; empty: the run passed
    line: str  # the final line a person reads

    @property
    def passed(self) -> bool:
        return not self.failures


def judge(result: dict[str, Any], error_bound_deg: float = DEFAULT_ERROR_BOUND_DEG) -> Outcome:
    """Pass only if the operation completed, contact was kept (by the truth log), max |e|
    is within the bound and the autopilot never held: a HOLD is a loss of control even when
    the plan still completes afterwards."""
    found: list[tuple[str, str]] = []
    if not result.get("completed"):
        found.append(("not_completed", str(result.get("problem") or "")))
    lost = result.get("lost_contact")
    if lost:
        found.append(("contact_lost", ""))
    elif lost is None:
        found.append(("contact_unknown", ""))
    error = result.get("max_abs_error_deg")
    if error is None or not error <= error_bound_deg:
        shown = "no rotation samples" if error is None else f"{error:.2f} deg"
        found.append(("error_bound", f"{shown} > {error_bound_deg:g} deg"))
    holds = result.get("autopilot_holds") or 0
    if holds:
        found.append(("autopilot_held", f"{holds} HOLD{'s' if holds != 1 else ''}"))
    if not found:
        return Outcome((), f"bimppi demo: PASSED: completed, contact kept, max |e| "
                           f"{error:.2f} deg <= {error_bound_deg:g} deg, no autopilot HOLD")
    said = "; ".join(f"{code} ({FAILURE_REASONS[code]}{': ' + detail if detail else ''})"
                     for code, detail in found)
    return Outcome(tuple(code for code, _ in found), f"bimppi demo: FAILED: {said}")


# --- the run ------------------------------------------------------------------------------
@dataclass
class DemoOptions:
    plan: str = "full"
    controller: str | None = None
    vehicle_config: str | None = None
    companion_config: str | None = None
    rate: float = 6.0
    direction: int = 1
    speedup: float = DEFAULT_SPEEDUP
    seed: int = 1
    out: Path | None = None
    sitl_config: Path | None = None
    quiet: bool = False
    error_bound_deg: float = DEFAULT_ERROR_BOUND_DEG  # max |e| above this fails the run
    autopilot_link: Callable[[int], int] | None = None  # see harness.Session
    lockstep_s: float | None = None  # the SITL's --lockstep (None: wall-clock pacing)


def run_demo(opts: DemoOptions, say: Callable[[str], None] = echo_print) -> dict[str, Any]:
    if opts.plan not in PLAN_KINDS:
        raise ValueError(f"--plan must be one of {', '.join(PLAN_KINDS)}")
    out = opts.out or Path.cwd() / time.strftime(f"bimppi-demo-{opts.plan}-%Y%m%d-%H%M%S")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "scenario.yaml"
    scenario.write_text(scenario_yaml(opts.plan), encoding="utf-8")
    from . import config as vehicle_config

    cfg = vehicle_config.load(opts.vehicle_config)
    controller = opts.controller or cfg.controller.kind
    result: dict[str, Any] = {"plan": opts.plan, "controller": controller, "completed": False,
                              "lost_contact": None, "max_abs_error_deg": None,
                              "mean_error_deg": None, "rms_error_deg": None,
                              "frames_sent": None, "frames_rejected": None,
                              "output_dir": str(out)}
    say(f"bimppi demo: {opts.plan} inspection at {opts.rate:g} deg/s, controller "
        f"{controller}, SITL speedup {opts.speedup:g}, seed {opts.seed}; output {out}")
    session = Session(out, scenario=scenario, seed=opts.seed, speedup=opts.speedup,
                      vehicle_config=opts.vehicle_config, controller=opts.controller,
                      companion_config=opts.companion_config, sitl_config=opts.sitl_config,
                      autopilot_link=opts.autopilot_link, lockstep_s=opts.lockstep_s)
    problem = ""
    try:
        problem = _drive(session, opts, PLAN_KINDS[opts.plan], say)
    finally:
        frames = session.gcs.seen.named.get(NV_FRAMES)
        holds = sum(1 for t in session.gcs.texts(AUTOPILOT) if t.startswith(TEXT_STREAM_LOST))
        timeline = list(session.gcs.seen.timeline)
        session.close()
    result["completed"] = not problem
    if problem:
        say(f"bimppi demo: NOT completed: {problem}")
        result["problem"] = problem
        for proc in (session.sitl, session.node):
            if proc is not None and proc.tail():
                say(f"--- {proc.name} log (last lines) ---\n{proc.tail()}")
    cols = read_all_samples(session.log_dir)
    result.update({k: (None if isinstance(v, float) and math.isnan(v) else
                       round(v, 3) if isinstance(v, float) else v)
                   for k, v in tracking_metrics(cols).items() if k != "samples"})
    stats_frames = frames_from_stats(session.log_dir)
    result["frames_sent"] = stats_frames if stats_frames is not None else \
        (int(frames) if frames is not None else None)
    truth = truth_summary(session.truth)
    truth_holds = truth.pop("truth_holds")
    result["neutral_crossings"] = crossings_per_output(cols, cfg.pwm.deadband_us)
    result.update(truth)
    # Stream losses (host stalls x speedup; ideally 0). The truth log's count also sees a
    # HOLD whose STATUSTEXT the ground station missed.
    result["autopilot_holds"] = max(holds, truth_holds or 0)
    outcome = judge(result, opts.error_bound_deg)
    result.update({"outcome": "passed" if outcome.passed else "failed",
                   "failures": list(outcome.failures), "error_bound_deg": opts.error_bound_deg,
                   "verdict": outcome.line})
    marks = event_marks(timeline, hold_times(session.truth))
    plots = write_plots(cols, out, f"{opts.plan} at {opts.rate:g} deg/s, {controller}", marks)
    result["plots"] = [str(p) for p in plots] if isinstance(plots, list) else plots
    (out / "result.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result


def _drive(s: Session, opts: DemoOptions, kind: PlanKind, say: Callable[[str], None]) -> str:
    """The ground station's part; returns '' on success or what went wrong."""
    for step in (_vehicles_up, _armed_at_the_start, _inspection_entered):
        problem = step(s, kind, say)
        if problem:
            return problem
    problem = _plan_flown(s, opts, kind, say)
    if problem:
        return problem
    return _inspection_left(s, kind, say)


def _vehicles_up(s: Session, _kind: PlanKind, _say: Callable[[str], None]) -> str:
    if not s.wait_node_up():
        return "the companion did not come up (no HEARTBEAT)"
    if not s.gcs.wait(lambda x: x.ap_mode is not None, 20):
        return "the SITL vehicle did not come up"
    return ""


def _armed_at_the_start(s: Session, kind: PlanKind, say: Callable[[str], None]) -> str:
    """On the pipe top the ground station arms; from the floor the pilot arms and flies to
    the pipe's underside in R."""
    if kind is not PlanKind.BOTTOM_TO_TOP:
        ok, why = s.arm()
        return "" if ok else why
    say("pilot: REVERSE flight from the floor to the pipe's underside")
    if not s.gcs.wait(lambda x: x.ap_armed, s.wall(5)):
        return "the pilot did not arm"
    # The operator asks for I once they see the gear on the pipe: the companion infers
    # contact from the attitude only, which a vehicle hovering below the pipe also passes.
    if not _wait_for_contact(s.truth, "pipe", s.wall(20)):
        return "the pilot did not reach the pipe's underside"
    return ""


def _inspection_entered(s: Session, _kind: PlanKind, say: Callable[[str], None]) -> str:
    say("vehicle armed; asking the companion for I")
    result, why = s.request_regime(Regime.I, timeout=s.wall(20))
    return "" if result == MAV_RESULT_ACCEPTED else f"I refused: {why}"


def _plan_flown(s: Session, opts: DemoOptions, kind: PlanKind,
                say: Callable[[str], None]) -> str:
    t_plan = time.monotonic()
    result, why = s.gcs.until_accepted(plan_command(kind, opts.rate, opts.direction),
                                       timeout=s.wall(10))
    if result != MAV_RESULT_ACCEPTED:
        return f"plan refused: {why}"
    sweep = PLAN_SWEEP_DEG[kind]
    duration = sweep / opts.rate
    say(f"plan {opts.plan} running: {sweep:g} deg at {opts.rate:g} deg/s (~{duration:.0f} s "
        f"simulated, ~{duration / opts.speedup:.0f} s here)")
    done = _plan_end(s, since=t_plan, timeout=2 * s.wall(duration + PLAN_END_SLACK_S))
    if done is None or "complete" not in done:
        s.gcs.command(NODE, abort_command())
        return f"plan did not complete ({done or 'timed out'})"
    say(done)
    return ""


def _plan_end(s: Session, since: float, timeout: float) -> str | None:
    """The companion's newest text that ends the plan (completed, ended or aborted)."""
    deadline = time.monotonic() + timeout
    while True:
        ends = [t for t in s.gcs.texts(NODE, since) if t.startswith("PLAN:") and
                ("complete" in t or "ended" in t or "aborted" in t)]
        if ends or time.monotonic() >= deadline:
            return ends[-1] if ends else None
        time.sleep(CONTACT_POLL_S)


def _inspection_left(s: Session, kind: PlanKind, say: Callable[[str], None]) -> str:
    target = Regime.R if kind is PlanKind.TOP_TO_BOTTOM else Regime.N
    result, why = s.request_regime(target, timeout=s.wall(10))
    if result != MAV_RESULT_ACCEPTED:
        return f"leaving I for {target.name} refused: {why}"
    if not s.wait_regime(target, s.wall(10)):
        return f"the companion did not reach {target.name}"
    say(f"companion back in {target.name}")
    if kind is PlanKind.TOP_TO_BOTTOM:
        say("pilot: REVERSE flight from the pipe's underside to the floor")
        if not s.gcs.wait(lambda x: not x.ap_armed, s.wall(15)):
            return "the vehicle did not land on the floor and disarm"
        say("landed on the floor on the top landing gear, disarmed")
    return ""


def _wait_for_contact(truth: Path, contact: str, timeout: float) -> bool:
    """Until the SITL truth log's newest row shows `contact` (the operator's eyes)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if last_contact(truth) == contact:
            return True
        time.sleep(CONTACT_POLL_S)
    return False


# --- the figures --------------------------------------------------------------------------
def event_marks(timeline: Sequence[tuple[float | None, str, str]],
                holds_s: Sequence[float]) -> list[Mark]:
    """What the figures mark: the autopilot's HOLDs (from the truth log) and the plan's
    pauses, aborts and SAFE stops (the companion's texts, at the simulated time the
    ground station received them)."""
    marks = [Mark(t, "hold") for t in holds_s]
    for t, who, text in timeline:
        if t is None or who != NODE:
            continue
        if text.startswith("PLAN: paused"):
            marks.append(Mark(t, "pause"))
        elif text.startswith("PLAN:") and "aborted" in text:
            marks.append(Mark(t, "abort"))
        elif text.startswith("SAFE:"):
            marks.append(Mark(t, "stop"))
    return marks


def write_plots(cols: dict[str, list[Any]], out: Path, title: str,
                marks: Sequence[Mark] = ()) -> list[Path] | str:
    """The paper's Figs. 10-11 from the companion log, the report's figures over the whole
    run; a message if matplotlib is absent."""
    if not any(s.startswith("I") for s in cols["state"]):
        return "plots skipped: no inspection samples in the log"
    samples = samples_from_columns(cols, "companion log")
    try:
        return [fig10(samples, out / "roll_tracking.png", marks=marks, title=title),
                fig11(samples, out / "pwm.png", marks=marks, title=f"Motor PWM: {title}")]
    except PlotUnavailableError as exc:
        return f"plots skipped: {exc}"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo", help="a whole inspection on the simulated vehicle, with metrics and plots",
        description="Start the SITL vehicle and the companion, arm, enter I, run a plan, "
                    "return to N (or R), print the tracking metrics and write the plots.")
    p.add_argument("--plan", choices=list(PLAN_KINDS), default="full")
    p.add_argument("--controller", choices=("sdre", "integral_sdre", "servo_sdre", "pid"),
                   help="controller kind (default: the vehicle config's)")
    p.add_argument("--config", metavar="YAML|NAME", default="tuned",
                   help="vehicle/controller configuration: a file, or a shipped name "
                        "(default 'tuned'; 'paper' for the paper's weights)")
    p.add_argument("--companion-config", metavar="YAML", help="companion settings file")
    p.add_argument("--rate", type=float, default=6.0, help="roll rate, deg/s (default 6)")
    p.add_argument("--direction", type=int, choices=(1, -1), default=1)
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP,
                   help="SITL simulated seconds per wall second (default "
                        f"{DEFAULT_SPEEDUP:g}; in lock-step an upper bound)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", metavar="DIR", type=Path,
                   help="output folder (default ./bimppi-demo-PLAN-TIMESTAMP)")
    p.add_argument("--sitl-config", metavar="YAML", type=Path, help="SITL sim config")
    p.add_argument("--error-bound", type=float, default=DEFAULT_ERROR_BOUND_DEG,
                   metavar="DEG", help="max |e| above this fails the run (default "
                                       f"{DEFAULT_ERROR_BOUND_DEG:g} deg)")
    pacing = p.add_mutually_exclusive_group()
    pacing.add_argument("--lockstep", type=float, nargs="?", const=DEFAULT_LOCKSTEP_S,
                        metavar="WAIT_S",
                        help="the default: the SITL waits for the companion's answer to each "
                             "sample while it streams (up to WAIT_S wall seconds, default "
                             f"{DEFAULT_LOCKSTEP_S:g}), so the host's load cannot make it HOLD")
    pacing.add_argument("--wall-clock", action="store_true",
                        help="pace the SITL by the wall clock only, as a real vehicle: a host "
                             "stall longer than INSP_TMO_MS / speedup makes the autopilot HOLD")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--job", metavar="FILE", type=Path,
                   help="fly this inspection job instead of a plan, killing and restarting "
                        "the companion mid-job, and write its coverage report (docs/jobs.md)")
    p.add_argument("--kill-after-stop", type=int, metavar="N",
                   help="with --job: kill the companion after stop N (default: the middle "
                        "stop; -1: never)")
    p.set_defaults(func=run)


def lockstep_wait(args: argparse.Namespace) -> float | None:
    """The SITL's lock-step wait the command line asks for (None: wall-clock pacing)."""
    if args.wall_clock:
        return None
    return DEFAULT_LOCKSTEP_S if args.lockstep is None else args.lockstep


def run(args: argparse.Namespace) -> int:
    if args.job is not None:
        from .demo_job import run as run_job

        return run_job(args)
    opts = DemoOptions(plan=args.plan, controller=args.controller,
                       vehicle_config=args.config, companion_config=args.companion_config,
                       rate=args.rate, direction=args.direction, speedup=args.speedup,
                       seed=args.seed, out=args.out, sitl_config=args.sitl_config,
                       error_bound_deg=args.error_bound, lockstep_s=lockstep_wait(args))
    if not opts.rate > 0:
        print("bimppi demo: --rate must be > 0", file=sys.stderr)
        return 2
    if not opts.error_bound_deg > 0:
        print("bimppi demo: --error-bound must be > 0", file=sys.stderr)
        return 2
    result = run_demo(opts)
    if args.json:
        print(json.dumps({k: result.get(k) for k in JSON_KEYS}))
        print(result["verdict"], file=sys.stderr)  # stdout stays one JSON object
    else:
        print(_summary(result))
        print(result["verdict"])
    return 0 if result["outcome"] == "passed" else 1


# What `--json` prints (docs/companion.md explains each).
JSON_KEYS = ("plan", "controller", "outcome", "failures", "completed", "lost_contact",
             "max_abs_error_deg", "error_bound_deg", "mean_error_deg", "rms_error_deg",
             "autopilot_holds", "neutral_crossings", "frames_sent", "frames_rejected",
             "output_dir")


def _summary(r: dict[str, Any]) -> str:
    def f(v: Any) -> str:
        return "n/a" if v is None else f"{v:.2f}" if isinstance(v, float) else str(v)

    lines = [
        f"plan {r['plan']}, controller {r['controller']}: "
        f"{'operation completed' if r['completed'] else 'operation NOT completed'}",
        f"  max |e| {f(r['max_abs_error_deg'])} deg, mean e {f(r['mean_error_deg'])} deg, "
        f"rms e {f(r['rms_error_deg'])} deg (rotation phase; e = phi - phi_ref)",
        f"  neutral crossings per output 1-4 in I: {f(r.get('neutral_crossings'))}",
        f"  contact lost: {f(r['lost_contact'])}; frames sent {f(r['frames_sent'])}, "
        f"rejected by the autopilot {f(r['frames_rejected'])}; autopilot HOLDs "
        f"{f(r.get('autopilot_holds'))}",
    ]
    plots = r.get("plots")
    if isinstance(plots, list):
        lines.append("  plots: " + ", ".join(plots))
    elif plots:
        lines.append(f"  {plots}")
    lines.append(f"  output: {r['output_dir']}")
    return "\n".join(lines)


