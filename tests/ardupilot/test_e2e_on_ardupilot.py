"""The companion end-to-end suite's ArduPilot variants (tests/e2e, marker `ardupilot`),
unchanged, against a patched ArduCopter SITL flown on the JSON backend. Skipped visibly
unless BIMPPI_ARDUPILOT_SITL names the binary and the e2e suite is in this checkout."""

from __future__ import annotations

import pytest
from ardupilot_harness import (
    REPO,
    ArduPilotSitl,
    CaseResult,
    collect,
    report_case,
    run_suite,
    skip_reason,
)

SUITE = "tests/e2e"
SELECT = ["-m", "ardupilot"]


def _skip() -> str | None:
    if not (REPO / SUITE).is_dir():
        return "tests/e2e is not in this checkout"
    return skip_reason()


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "e2e_test" not in metafunc.fixturenames:
        return
    reason = _skip()
    if reason:
        metafunc.parametrize("e2e_test", [pytest.param("-", marks=pytest.mark.skip(
            reason=reason))])
        return
    names = collect(SUITE, {"BIMPPI_AUTOPILOT_URL": "udpin:127.0.0.1:9"}, SELECT)
    metafunc.parametrize("e2e_test", names)


@pytest.fixture(scope="module")
def e2e_results(ardupilot_sitl: ArduPilotSitl) -> dict[str, CaseResult]:
    return run_suite(SUITE, ardupilot_sitl.url, ardupilot_sitl.workdir,
                     {"BIMPPI_E2E_SPEEDUP": f"{ardupilot_sitl.speedup:g}",
                      # the pilot's link (arming, RC collective) and the backend's true state
                      "BIMPPI_AUTOPILOT_GCS_URL": ardupilot_sitl.gcs_url,
                      "BIMPPI_AUTOPILOT_TRUTH_LOG": str(ardupilot_sitl.truth_log)}, SELECT)


@pytest.mark.ardupilot
def test_e2e_on_ardupilot(e2e_test: str, e2e_results: dict[str, CaseResult],
                          ardupilot_sitl: ArduPilotSitl) -> None:
    report_case(e2e_test, e2e_results, ardupilot_sitl.workdir)
