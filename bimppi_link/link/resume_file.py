"""The resume file: what a restarted companion needs to take over a running inspection.

The inspection loop says what to keep (`ResumeState`); this module only writes it as JSON,
atomically, and reads it back at start, refusing a file that is unreadable, malformed or
older than `MAX_AGE_S` (a new inspection, not a restart). The learned estimate in it
(learned.py) is read back however old the file: like a parameter, it stays until the
configuration changes or the operator resets it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any

from .. import job as job_file
from .. import learned
from ..inspection_loop import ResumeState, SavedJob
from ..plans import Plan
from ..protocol import JobState, PlanKind
from ..schema import ConfigError

log = logging.getLogger("bimppi.link")

MAX_AGE_S = 600.0


def write(path: Path | None, state: ResumeState, wall: float | None = None) -> None:
    """Replace the file with `state` and the wall time it was taken at (`wall`, now if
    None); a failure is logged, not raised."""
    if path is None:
        return
    plan = state.plan
    data = {"sysid": state.sysid, "boot_ms": state.boot_ms, "phi": state.phi,
            "wall": time.time() if wall is None else wall, "streaming": state.streaming,
            "plan": None if plan is None else {
                "kind": int(plan.kind), "rate": plan.rate, "direction": plan.direction,
                "end": plan.end},
            "job": None if state.job is None else {
                # the job as its file's mapping: read back through job.py's own checks
                "job": dataclasses.asdict(state.job.job), "done": list(state.job.done),
                "state": int(state.job.state), "why": state.job.why,
                "swept": [list(arc) for arc in state.job.swept]},
            "estimate": None if state.estimate is None else learned.to_mapping(state.estimate)}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data), encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        log.warning("cannot write %s: %s", path, exc)


def read(path: Path | None) -> ResumeState | None:
    """The saved state, or None (no file, unreadable, too old)."""
    if path is None or not path.exists():
        return None
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        log.warning("ignoring unreadable %s: %s", path, exc)
        return None
    if not isinstance(data, dict):
        return None
    estimate = _estimate(data.get("estimate"))
    try:
        if time.time() - float(data.get("wall", 0)) > MAX_AGE_S:
            # too old for a takeover: a new inspection, with what was learned before
            return None if estimate is None \
                else ResumeState(None, None, None, False, None, None, estimate)
    except (TypeError, ValueError) as exc:
        log.warning("ignoring bad state file: %s", exc)
        return None
    sysid, boot_ms, phi = data.get("sysid"), data.get("boot_ms"), data.get("phi")
    return ResumeState(sysid if _is_int(sysid) else None,
                       boot_ms if _is_int(boot_ms) else None,
                       float(phi) if isinstance(phi, float | int) and not isinstance(phi, bool)
                       else None,
                       bool(data.get("streaming")), _plan(data.get("plan")),
                       _job(data.get("job")), estimate)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _plan(p: Any) -> Plan | None:
    if not isinstance(p, dict):
        return None
    try:
        return Plan(PlanKind(int(p["kind"])), float(p["rate"]), int(p["direction"]),
                    float(p["end"]))
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("ignoring bad state file: %s", exc)
        return None


def _job(j: Any) -> SavedJob | None:
    if not isinstance(j, dict):
        return None
    try:
        done = j["done"]
        if not isinstance(done, list) or not all(_is_int(k) for k in done):
            raise ValueError(f"job.done must be a list of stop numbers, got {done!r}")
        swept = j.get("swept", [])
        if not isinstance(swept, list) or not all(
                isinstance(a, list) and len(a) == 2 and all(
                    isinstance(x, float | int) and not isinstance(x, bool) and math.isfinite(x)
                    for x in a) for a in swept):
            raise ValueError(f"job.swept must be a list of [from, to] arcs (rad), got {swept!r}")
        return SavedJob(job_file.from_mapping(j["job"]), tuple(done), JobState(int(j["state"])),
                        str(j.get("why", "")), tuple((float(a), float(b)) for a, b in swept))
    except (KeyError, TypeError, ValueError, ConfigError) as exc:
        log.warning("ignoring the bad job in the state file: %s", exc)
        return None


def _estimate(e: Any) -> learned.LearnedEstimate | None:
    if e is None:
        return None
    try:
        return learned.from_mapping(e)
    except ValueError as exc:
        log.warning("ignoring the bad estimate in the state file: %s", exc)
        return None
