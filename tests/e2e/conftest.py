"""End-to-end: the companion as a process, the SITL vehicle as a process, the test as the
ground station, all over loopback UDP. The SITL runs in lock-step (BIMPPI_E2E_LOCKSTEP, the
wall seconds it waits for each answer, default 2; 0 = wall-clock pacing): while the
companion streams, simulated time waits for its answer to every sample, so the host's load
cannot make the autopilot HOLD, and the suite runs as fast as the CPU allows: the SITL's
BIMPPI_E2E_SPEEDUP (default 20 in lock-step, 1 without) is only a cap, above the pace a
lock-stepped sample allows here (4-10x), and the harness budgets its waits as if in real
time (Session.wall). Pauses are in simulated time (GroundStation.sleep_sim). Nothing here
asserts on wall-clock timing. tests/e2e/test_lockstep.py and tests/faults keep runs in
real time beside it.

BIMPPI_AUTOPILOT_URL=udpout:HOST:PORT runs the autopilot-agnostic part of the suite against
that autopilot (a patched ArduPilot SITL); otherwise those variants are skipped visibly.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from bimppi_link.harness import Session

_LOCKSTEP_S = float(os.environ.get("BIMPPI_E2E_LOCKSTEP", "2"))
LOCKSTEP_S: float | None = _LOCKSTEP_S if _LOCKSTEP_S > 0 else None
SPEEDUP = float(os.environ.get("BIMPPI_E2E_SPEEDUP", "20" if LOCKSTEP_S else "1"))
REPO = Path(__file__).resolve().parents[2]
TUNED = REPO / "configs" / "tuned.yaml"


@pytest.fixture
def session_factory(tmp_path: Path) -> Iterator:  # type: ignore[type-arg]
    made: list[Session] = []

    def make(**kw: object) -> Session:
        kw.setdefault("seed", 3)
        kw.setdefault("speedup", SPEEDUP)
        kw.setdefault("scenario", None)
        if not kw.get("autopilot_url"):
            kw.setdefault("lockstep_s", LOCKSTEP_S)
        s = Session(tmp_path / f"run{len(made)}", **kw)  # type: ignore[arg-type]
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def autopilot_url() -> str | None:
    return os.environ.get("BIMPPI_AUTOPILOT_URL") or None


def ardupilot(fn):  # type: ignore[no-untyped-def]
    """The ArduPilot variant of a test: marked `ardupilot`, skipped visibly without a URL."""
    skip = pytest.mark.skipif(autopilot_url() is None,
                              reason="BIMPPI_AUTOPILOT_URL not set: no patched ArduPilot "
                                     "SITL to run the ArduPilot variant against")
    return pytest.mark.ardupilot(skip(fn))
