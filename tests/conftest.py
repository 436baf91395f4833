"""Shared test settings for hypothesis.

- "project" (the default): no deadline (a loaded 2-core machine must not time-fail a
  property) and derandomized, so a run draws the same examples as the last one: a property
  test then fails in CI only when the code or the test changed, never by the draw.
- "explore" (HYPOTHESIS_PROFILE=explore): fresh random examples, 1000 where a test sets no
  count of its own, to look for new counterexamples; whatever it finds becomes an
  @example or a fix.
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile("project", deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", parent=settings.get_profile("project"),
                          derandomize=False, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "project"))
