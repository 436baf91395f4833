"""The contract conformance suite (tests/contract), unchanged, against a patched ArduCopter
SITL flown on the JSON backend: one subprocess run of the suite, one result here per
contract test. Skipped visibly unless BIMPPI_ARDUPILOT_SITL names the binary.

Known differences that are not yet fixed on either side are listed in KNOWN with the
reason (docs/ardupilot-sitl.md, "Verified"); they are reported as xfail, and as failures
with BIMPPI_ARDUPILOT_STRICT=1.
"""

from __future__ import annotations

import os

import pytest
from ardupilot_harness import (
    ArduPilotSitl,
    CaseResult,
    collect,
    report_case,
    run_suite,
    skip_reason,
)

SUITE = "tests/contract"
STRICT = os.environ.get("BIMPPI_ARDUPILOT_STRICT") == "1"
WALL_TIMEOUT = os.environ.get("BIMPPI_CONTRACT_WALL_TIMEOUT", "60")

# contract test name -> why it fails on the patched ArduCopter today. None is open: the
# differences found so far (arming delay, stream-rate parameter names, RC_CHANNELS not
# requested, a command lost behind a garbage burst, and a rounding test whose uneven frame
# rolled the vehicle off the pipe so that every later arming check failed) are fixed.
KNOWN: dict[str, str] = {}


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "contract_test" not in metafunc.fixturenames:
        return
    reason = skip_reason()
    if reason:
        metafunc.parametrize("contract_test", [pytest.param("-", marks=pytest.mark.skip(
            reason=reason))])
        return
    # a dummy URL: collecting must not start the SITL vehicle
    names = collect(SUITE, {"BIMPPI_AUTOPILOT_URL": "udpin:127.0.0.1:9"})
    metafunc.parametrize("contract_test", names)


@pytest.fixture(scope="module")
def contract_results(ardupilot_sitl: ArduPilotSitl) -> dict[str, CaseResult]:
    return run_suite(SUITE, ardupilot_sitl.url, ardupilot_sitl.workdir,
                     {"BIMPPI_CONTRACT_WALL_TIMEOUT": WALL_TIMEOUT})


@pytest.mark.ardupilot
def test_contract_on_ardupilot(contract_test: str, contract_results: dict[str, CaseResult],
                               ardupilot_sitl: ArduPilotSitl) -> None:
    known = KNOWN.get(contract_test.split("[", 1)[0]) or KNOWN.get(contract_test)
    report_case(contract_test, contract_results, ardupilot_sitl.workdir,
                None if STRICT else known)
