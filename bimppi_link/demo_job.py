"""`bimppi demo --job FILE`: a job flown by the companion on the SITL vehicle, the companion
killed (SIGKILL) and restarted mid-job, judged from the SITL's own records, with the job's
coverage report.

The ground station uploads the job to the companion by the mission protocol, as `bimppi gcs
job load` does (docs/jobs.md), and starts it with MAV_CMD_JOB_START once the companion is in I.
After the stop `kill_after_stop` is recorded, the companion is killed and started again: it
takes the vehicle over in INSPECT and goes on at the next undone stop. The verdict
(`judge_job`, pure) is the SITL's: every stop captured once by its camera, each capture at
its stop within the dwell tolerance (the true roll), no truth-log sample inside a keep-out
sector, and the companion's stops CSV complete.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from . import job as job_file
from .demo import lockstep_wait
from .demo_scenario import scenario_yaml
from .gcs.commands import ExitCode
from .gcs.coverage import StopRecord, read_stops_csv
from .harness import NODE, Session, echo_print, raw_command
from .link.node import STOPS_CSV
from .protocol import MAV_CMD_JOB_START, MAV_RESULT_ACCEPTED, Regime
from .run_metrics import read_all_samples
from .schema import ConfigError

JOB_STATE = "I-JOB"  # the companion log's rows of the job (modes.State.JOB)


@dataclass(frozen=True)
class JobVerdict:
    stops: int  # in the job
    captured: tuple[int, ...]  # stop indices the SITL camera captured
    worst_capture_error_deg: float  # |true roll at a capture - its stop|, the worst
    outside_tolerance: tuple[int, ...]  # stops captured farther than the tolerance
    sector_samples: int  # truth-log samples inside a keep-out sector
    recorded: tuple[int, ...]  # stops in the companion's stops CSV, in its order
    problems: tuple[str, ...] = field(default=())

    @property
    def passed(self) -> bool:
        return not self.problems


def _off(angle_deg: float, target_deg: float) -> float:
    return abs((angle_deg - target_deg + 180.0) % 360.0 - 180.0)


def judge_job(job: job_file.JobFile, truth_phi_rad: Sequence[float],
              captures: dict[int, float], records: Sequence[StopRecord]) -> JobVerdict:
    """The job's verdict from the SITL's true roll trace, its camera's captures (sequence
    -> true roll, deg; a stop's sequence is its index + 1) and the companion's records."""
    stops = job_file.stops(job.job)
    tolerance = job.job.dwell.tolerance_deg
    errors = {s.index: _off(captures[s.index + 1], s.angle_deg) for s in stops
              if s.index + 1 in captures}
    outside = tuple(k for k, e in errors.items() if e > tolerance)
    inside = sum(1 for phi in truth_phi_rad
                 if any(k.contains(math.degrees(phi)) for k in job.keep_out))
    recorded = tuple(r.stop for r in records)
    problems = []
    missing = [s.index for s in stops if s.index not in errors]
    if missing:
        problems.append(f"stops never captured: {missing}")
    if outside:
        problems.append(f"stops captured outside ±{tolerance:g} deg: {list(outside)}")
    if inside:
        problems.append(f"{inside} truth samples inside a keep-out sector")
    if recorded != tuple(s.index for s in stops):
        problems.append(f"the stops CSV holds {list(recorded)}, not every stop once in order")
    return JobVerdict(len(stops), tuple(sorted(errors)), max(errors.values(), default=math.nan),
                      outside, inside, recorded, tuple(problems))


def run_job_demo(job_path: Path, out: Path | None = None, *, vehicle_config: str = "tuned",
                 speedup: float = 2.0, seed: int = 1, lockstep_s: float | None = None,
                 kill_after_stop: int | None = None,
                 say: Callable[[str], None] = echo_print) -> dict[str, Any]:
    """Fly the job (see the module); the result as a dict (also out/result.json)."""
    job = job_file.load(job_path)
    total = len(job_file.stops(job.job))
    kill_at = total // 2 - 1 if kill_after_stop is None else kill_after_stop
    out = Path(out or Path.cwd() / time.strftime("bimppi-demo-job-%Y%m%d-%H%M%S")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "scenario.yaml"  # on the pipe top; the stick up once in INSPECT
    scenario.write_text(scenario_yaml("full"), encoding="utf-8")
    say(f"bimppi demo --job: {job.name or job_path} ({total} stops), the companion killed "
        f"after stop {kill_at}; SITL speedup {speedup:g}; output {out}")
    s = Session(out, scenario=scenario, seed=seed, speedup=speedup,
                vehicle_config=vehicle_config, lockstep_s=lockstep_s)
    try:
        problem = _fly(s, job, total, kill_at, say)
    finally:
        s.close()
    stops_csv = s.log_dir / STOPS_CSV
    records = read_stops_csv(stops_csv) if stops_csv.exists() else []
    from sitl.camera import captures_in_log
    from sitl.truthlog import rows

    sitl_log = out / "sitl.log"
    captures = captures_in_log(sitl_log.read_text(errors="replace")) if sitl_log.exists() \
        else {}
    truth = [float(r["roll_unwrapped_rad"]) for r in rows(s.truth)]
    verdict = judge_job(job, truth, captures, records)
    problems = ([problem] if problem else []) + list(verdict.problems)
    result: dict[str, Any] = {"job": str(job_path), "outcome": "failed" if problems
                              else "passed", "problems": problems, **asdict(verdict),
                              "output_dir": str(out)}
    result["report"] = _report(out, job_path, stops_csv, s.log_dir)
    (out / "result.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result


def _fly(s: Session, job: job_file.JobFile, total: int, kill_at: int,
         say: Callable[[str], None]) -> str:
    """The ground station's part: '' or what went wrong."""
    if not s.wait_node_up():
        return "the companion did not come up (no HEARTBEAT)"
    verdict = s.gcs.upload_job(job, timeout=s.wall(30))  # as `bimppi gcs job load`
    if verdict is None or verdict.exit_code != ExitCode.ACCEPTED:
        return verdict.summary if verdict is not None else "job load: no answer"
    say(verdict.summary)
    ok, why = s.arm()
    if not ok:
        return why
    result, why = s.request_regime(Regime.I, timeout=s.wall(20))
    if result != MAV_RESULT_ACCEPTED:
        return f"I refused: {why}"
    result, why = s.gcs.until_accepted(raw_command(MAV_CMD_JOB_START), timeout=s.wall(15))
    if result != MAV_RESULT_ACCEPTED:
        return f"JOB_START refused: {why}"
    say("job started")
    if 0 <= kill_at < total - 1:
        # in simulated time: in lock-step the host's load slows the simulation
        if not s.gcs.wait_text_sim(NODE, f"JOB: stop {kill_at}/{total}", 300.0):
            return f"stop {kill_at} was never recorded"
        s.gcs.sleep_sim(2.0)  # on the way to the next stop
        s.node.kill()
        killed = time.monotonic()
        say(f"companion killed after stop {kill_at}: restarting it")
        s.node = s.start_node("companion-restarted")
        if not s.gcs.wait_text(NODE, "resumed in INSPECT: job", s.wall(20), since=killed):
            return "the restarted companion did not take the job over"
    done = s.gcs.wait_text_sim(NODE, "JOB: complete", 60.0 * total)
    if done is None:
        return "the job did not complete"
    say(done)
    if s.sitl is not None:
        s.sitl.stop()  # its logs complete
    return ""


def _report(out: Path, job_path: Path, stops_csv: Path, log_dir: Path) -> list[str] | str:
    """The coverage report (coverage.csv/.md/.png) of the job's logged rows."""
    if not stops_csv.exists():
        return "no report: the companion recorded no stop"
    from .gcs.coverage_plot import job_report

    cols = read_all_samples(log_dir)
    phi = [p for p, state in zip(cols["phi_rad"], cols["state"], strict=True)
           if state == JOB_STATE]
    try:
        return [str(p) for p in job_report(out / "report", job_path, stops_csv, phi)]
    except ImportError as exc:  # matplotlib is optional
        return f"report skipped: {exc}"


def run(args: argparse.Namespace) -> int:
    """`bimppi demo --job FILE` (demo.py's parser)."""
    try:
        result = run_job_demo(args.job, args.out, vehicle_config=args.config,
                              speedup=args.speedup, seed=args.seed,
                              lockstep_s=lockstep_wait(args),
                              kill_after_stop=args.kill_after_stop)
    except ConfigError as exc:
        print(f"bimppi demo: {args.job}: {exc}")
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        v = result
        print(f"job {v['job']}: {len(v['captured'])} of {v['stops']} stops captured, worst "
              f"{v['worst_capture_error_deg']:.2f} deg from its stop (true roll), "
              f"{v['sector_samples']} samples in a keep-out sector")
        for p in v["problems"]:
            print(f"  {p}")
        print(f"  report: {v['report']}")
        print(f"  output: {v['output_dir']}")
        print(f"demo {v['outcome'].upper()}")
    return 0 if result["outcome"] == "passed" else 1
