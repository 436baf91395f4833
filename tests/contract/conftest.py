"""The contract suite's fixtures: an autopilot reachable through one MAVLink URL.

By default a SITL vehicle (``python -m sitl --speedup K``) is started on free loopback
ports for the session and stopped afterwards. With BIMPPI_AUTOPILOT_URL set (for example
``udpout:127.0.0.1:14551`` for a patched ArduPilot SITL), the suite talks to that instead
and starts nothing. See docs/contract-tests.md.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
from contract_client import Autopilot, armed

from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import CopterMode

SPEEDUP = float(os.environ.get("BIMPPI_CONTRACT_SPEEDUP", "4"))
# Lock-step (sitl --lockstep): while the client streams, simulated time waits for its answer
# to each sample, so a stalled test process cannot make the vehicle HOLD mid-test; when the
# client stops streaming the vehicle waits this long once, then runs free.
LOCKSTEP_WAIT_S = float(os.environ.get("BIMPPI_CONTRACT_LOCKSTEP_WAIT", "0.5"))
TELEMETRY_HZ = 50.0  # ATTITUDE and SERVO_OUTPUT_RAW during the suite (keeps the load low)


@pytest.fixture(scope="session")
def autopilot_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    url = os.environ.get("BIMPPI_AUTOPILOT_URL")
    if url:
        yield url
        return
    companion, gcs = free_udp_port(), free_udp_port()
    log = tmp_path_factory.mktemp("sitl") / "sitl.log"
    with log.open("w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl", "--speedup", f"{SPEEDUP:g}",
             "--lockstep", f"{LOCKSTEP_WAIT_S:g}",
             "--companion", f"udpin:127.0.0.1:{companion}", "--gcs", f"udpin:127.0.0.1:{gcs}"],
            stdout=fh, stderr=subprocess.STDOUT)
        try:
            time.sleep(0.2)
            if proc.poll() is not None:
                pytest.fail(f"the SITL vehicle exited at once: {log.read_text()}")
            yield f"udpout:127.0.0.1:{companion}"
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture
def ap(autopilot_url: str) -> Iterator[Autopilot]:
    """A fresh companion-side connection; the autopilot disarmed in STABILIZE, RC released,
    telemetry at TELEMETRY_HZ."""
    client = Autopilot(autopilot_url)
    try:
        client.hello()
        client.rc_throttle(0)
        client.interval(30, TELEMETRY_HZ)  # ATTITUDE
        client.interval(36, TELEMETRY_HZ)  # SERVO_OUTPUT_RAW (and the echo)
        # RC_CHANNELS as the companion asks for it: the contract streams what is requested,
        # and a real autopilot's defaults may stream nothing.
        client.interval(65, 10)
        hb = client.last_heartbeat
        if armed(hb):
            client.arm(False, force=True)
        if hb.custom_mode != CopterMode.STABILIZE:
            client.set_mode(CopterMode.STABILIZE)
        client.wait_heartbeat(lambda m: not armed(m) and m.custom_mode == 0,
                              "disarmed STABILIZE")
        yield client
    finally:
        client.close()
