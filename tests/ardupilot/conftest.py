"""Fixtures that need the real (patched) ArduCopter SITL binary; skipped visibly without it.

See ardupilot_harness.py for the environment variables and docs/ardupilot-sitl.md.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from ardupilot_harness import ArduPilotSitl, skip_reason


@pytest.fixture(scope="module")
def ardupilot_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ArduPilotSitl]:
    """A freshly booted ArduCopter SITL on the JSON backend (one per test module), landed
    on top of the pipe, disarmed, EKF attitude and height ready."""
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    h = ArduPilotSitl(tmp_path_factory.mktemp("ardupilot"))
    h.start()
    try:
        yield h
    finally:
        h.stop()
