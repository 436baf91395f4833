"""End-to-end: the companion as a process, the SITL vehicle as a process, the test as the
ground station, all over loopback UDP. Simulated time runs at BIMPPI_E2E_SPEEDUP (default 1)
times the wall clock; nothing here asserts on wall-clock timing. A host stall of more than
INSP_TMO / speedup (100 ms at 1) makes the autopilot HOLD; results report `autopilot_holds`.

BIMPPI_AUTOPILOT_URL=udpout:HOST:PORT runs the autopilot-agnostic part of the suite against
that autopilot (a patched ArduPilot SITL); otherwise those variants are skipped visibly.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from bimppi_link.demo import Session

SPEEDUP = float(os.environ.get("BIMPPI_E2E_SPEEDUP", "1"))
REPO = Path(__file__).resolve().parents[2]
TUNED = REPO / "configs" / "tuned.yaml"


@pytest.fixture
def session_factory(tmp_path: Path) -> Iterator:  # type: ignore[type-arg]
    made: list[Session] = []

    def make(**kw: object) -> Session:
        kw.setdefault("seed", 3)
        kw.setdefault("speedup", SPEEDUP)
        kw.setdefault("scenario", None)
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
