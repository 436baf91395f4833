"""Shared test settings: hypothesis profiles, and how the tests share the CPUs.

Hypothesis:

- "project" (the default): no deadline (a loaded 2-core machine must not time-fail a
  property) and derandomized, so a run draws the same examples as the last one: a property
  test then fails in CI only when the code or the test changed, never by the draw.
- "explore" (HYPOTHESIS_PROFILE=explore): fresh random examples, 1000 where a test sets no
  count of its own, to look for new counterexamples; whatever it finds becomes an
  @example or a fix.

CPUs: the suite runs on one worker more than the CPUs (pytest-xdist, `-n auto` in
pyproject.toml and `pytest_xdist_auto_num_workers` below; `-n 0` runs it in one process).
A quarter of a worker's time is spent waiting on the wall clock (heartbeats, timeouts, the
real-time tests), and the extra worker computes meanwhile; the tests hold under that load
by design (lock-step flights, real-time margins). A test module stays on one worker, so
its module-scoped fixtures (a flight, a virtual environment) are built once, and the
modules go out in collection order (`--no-loadscope-reorder`: the end-to-end flights
first, where xdist would put the modules with the most tests first and leave the long
flights to run alone at the end). Every test that may talk to a real autopilot shares one
group: there is one such autopilot (BIMPPI_AUTOPILOT_URL) or one fixed ArduPilot instance
number, and two tests must not fly it at once.
"""

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("project", deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", parent=settings.get_profile("project"),
                          derandomize=False, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "project"))


AUTOPILOT_GROUP = "one-real-autopilot"


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    return (os.cpu_count() or 1) + 1


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        real_autopilot = item.get_closest_marker("ardupilot") is not None \
            or item.path.parent.name in ("ardupilot", "contract")
        group = AUTOPILOT_GROUP if real_autopilot else item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(group))
