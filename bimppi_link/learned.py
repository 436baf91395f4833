"""The estimate the companion keeps, as ArduPilot keeps MOT_THST_HOVER across flights.

What the on-line identification learned on a pipe (identify.EstimatorState) is kept across
entries into I and, in the resume file, across restarts of the companion, together with the
configuration it was learned under (`under`: the vehicle, the estimator's prior and its
settings, as plain JSON data). Kept only while that configuration is the one flown: another
vehicle, pipe or prior discards it. A payload or pipe change the configuration does not
show needs the operator's reset (MAV_CMD_ESTIMATE_RESET, `bimppi gcs estimate reset`).

Pure: the mapping to and from the file's JSON, and the comparison of two configurations.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .identify import EstimatorState


@dataclass(frozen=True)
class LearnedEstimate:
    """An estimator's state and the configuration it was learned under."""

    state: EstimatorState
    under: Mapping[str, Any]  # JSON data (plain(): lists, not tuples)


def plain(value: Any) -> Any:
    """`value` as JSON reads it back (tuples become lists), so that a configuration just
    built compares equal to the one read from a file."""
    return json.loads(json.dumps(value, allow_nan=False))


def difference(then: Any, now: Any, path: str = "") -> str | None:
    """The first key whose value differs between two configurations (plain data), as
    "vehicle.mass_kg: 1.045 then, 1.345 now", or None when they are the same."""
    where = path or "configuration"
    if isinstance(then, dict) and isinstance(now, dict):
        for key in [*now, *(k for k in then if k not in now)]:  # the configuration's order
            sub = f"{path}.{key}" if path else str(key)
            if key not in then or key not in now:
                return f"{sub}: {_shown(then, key)} then, {_shown(now, key)} now"
            found = difference(then[key], now[key], sub)
            if found is not None:
                return found
        return None
    if isinstance(then, list) and isinstance(now, list) and len(then) == len(now):
        for i, (a, b) in enumerate(zip(then, now, strict=True)):
            found = difference(a, b, f"{where}[{i}]")
            if found is not None:
                return found
        return None
    return None if then == now else f"{where}: {then!r} then, {now!r} now"


def _shown(mapping: dict, key: Any) -> str:
    return repr(mapping[key]) if key in mapping else "not set"


def to_mapping(learned: LearnedEstimate) -> dict[str, Any]:
    """For the resume file's JSON."""
    s = learned.state
    return {"under": plain(learned.under),
            "theta": list(s.theta), "covariance": [list(r) for r in s.covariance],
            "residual_var": s.residual_var, "gram": [list(r) for r in s.gram],
            "samples": s.samples, "friction_seed": s.friction_seed}


def from_mapping(data: Any) -> LearnedEstimate:
    """The inverse of to_mapping; ValueError naming the first field that is missing or not
    an estimator's (EstimatorState.check)."""
    if not isinstance(data, dict):
        raise ValueError(f"estimate: must be a mapping, got {type(data).__name__}")
    missing = [k for k in ("under", "theta", "covariance", "residual_var", "gram", "samples")
               if k not in data]
    if missing:
        raise ValueError(f"estimate.{missing[0]}: missing")
    if not isinstance(data["under"], dict):
        raise ValueError("estimate.under: must be a mapping (the configuration)")
    residual, seed = data["residual_var"], data.get("friction_seed")
    for name, value in (("residual_var", residual), ("friction_seed", seed)):
        if value is not None and (isinstance(value, bool)
                                  or not isinstance(value, int | float)
                                  or not math.isfinite(value)):
            raise ValueError(f"estimate.{name}: must be a finite number, got {value!r}")
    state = EstimatorState(_rows(data["theta"], "theta", flat=True),
                           _rows(data["covariance"], "covariance"), float(residual),
                           _rows(data["gram"], "gram"), data["samples"],
                           None if seed is None else float(seed))
    try:
        state.check()
    except ValueError as exc:
        raise ValueError(f"estimate.{exc}") from None
    return LearnedEstimate(state, data["under"])


def _rows(value: Any, name: str, flat: bool = False) -> Any:
    """Lists of numbers as tuples (the shape is EstimatorState.check's)."""
    def number(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ValueError(f"estimate.{name}: must be numbers, got {x!r}")
        return float(x)

    if not isinstance(value, list):
        raise ValueError(f"estimate.{name}: must be a list, got {value!r}")
    if flat:
        return tuple(number(x) for x in value)
    if not all(isinstance(row, list) for row in value):
        raise ValueError(f"estimate.{name}: must be a list of rows, got {value!r}")
    return tuple(tuple(number(x) for x in row) for row in value)
