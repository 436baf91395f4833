"""Shared test settings: hypothesis must not time-fail on a loaded 2-core machine."""

from hypothesis import HealthCheck, settings

settings.register_profile("project", deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("project")
