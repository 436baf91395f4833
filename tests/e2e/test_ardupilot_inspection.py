"""A whole full-perimeter inspection flown by the real (patched) ArduCopter SITL on the JSON
backend: the companion drives it exactly as it drives the SITL vehicle. Skipped visibly
unless the ArduPilot harness (tests/ardupilot) runs this suite and sets
BIMPPI_AUTOPILOT_URL (the companion's link) and BIMPPI_AUTOPILOT_GCS_URL (the pilot's
link: arming and the RC collective the real firmware's HOLD would apply)."""

from __future__ import annotations

import csv
import os
import threading
import time
from pathlib import Path

import pytest

from bimppi_link.demo import read_all_samples, tracking_metrics
from bimppi_link.protocol import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_PLAN_START,
    MAV_RESULT_ACCEPTED,
    CopterMode,
    PlanKind,
    Regime,
)

from .conftest import TUNED, ardupilot, autopilot_url

PILOT_URL = os.environ.get("BIMPPI_AUTOPILOT_GCS_URL")
TRUTH = os.environ.get("BIMPPI_AUTOPILOT_TRUTH_LOG")
MAX_ERROR_DEG = 3.0  # the same bound as on the SITL vehicle
RC_PUSH = 1650  # RC3 once in I: HOLD would push 1175 us on every motor, about 1.9 m g


class Pilot:
    """The pilot's transmitter, as RC_CHANNELS_OVERRIDE from the GCS identity ArduPilot
    accepts overrides from, repeated so that it never times out."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=190)
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.throttle = 1000
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> None:
        hb = self.conn.wait_heartbeat(timeout=30)
        assert hb is not None, "no HEARTBEAT on the pilot's link"
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.conn.mav.rc_channels_override_send(1, 1, 65535, 65535, self.throttle,
                                                    65535, 65535, 65535, 65535, 65535)
            self._stop.wait(0.2)

    def arm(self, arm: bool = True) -> None:
        for _ in range(10):
            self.conn.mav.command_long_send(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            1 if arm else 0, 0, 0, 0, 0, 0, 0)
            m = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            if m is not None and m.command == MAV_CMD_COMPONENT_ARM_DISARM \
                    and m.result == MAV_RESULT_ACCEPTED:
                return
        raise AssertionError(f"ArduCopter did not {'arm' if arm else 'disarm'}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()


def _contact_lost_in_inspect(truth: Path) -> bool | None:
    if not truth.is_file():
        return None
    with truth.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return any(int(r["mode"]) == CopterMode.INSPECT and r["contact"] != "pipe" for r in rows
               if r.get("mode", "").isdigit())


@ardupilot
def test_full_perimeter_on_ardupilot(session_factory) -> None:  # type: ignore[no-untyped-def]
    if not PILOT_URL:
        pytest.skip("BIMPPI_AUTOPILOT_GCS_URL not set: the ArduPilot harness provides the "
                    "pilot's link")
    pilot = Pilot(PILOT_URL)
    pilot.start()
    s = session_factory(autopilot_url=autopilot_url(), vehicle_config=str(TUNED))
    try:
        assert s.wait_node_up(), s.node.tail()
        pilot.arm()
        result, why = s.request_regime(Regime.I, timeout=s.wall(30))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.gcs.wait_text("node", "contact push reached", s.wall(20)), s.node.tail()
        pilot.throttle = RC_PUSH  # in I the stick is the HOLD collective, not a climb
        time.sleep(1.0)
        result, why = s.gcs.until_accepted(MAV_CMD_PLAN_START, int(PlanKind.FULL_PERIMETER),
                                           6.0, 1, timeout=s.wall(10))
        assert result == MAV_RESULT_ACCEPTED, why
        done = s.gcs.wait_text("node", "PLAN: full complete", s.wall(80))
        pilot.throttle = 1000  # before N: in STABILIZE the stick is a climb again
        time.sleep(0.5)
        assert done, s.node.tail()
        result, why = s.request_regime(Regime.N, timeout=s.wall(15))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.wait_regime(Regime.N, s.wall(10))
        time.sleep(1.5)  # the companion flushes its logs once a second
        pilot.arm(False)  # landed on the pipe in N: leave the vehicle as it was found
    finally:
        pilot.close()
    m = tracking_metrics(read_all_samples(s.log_dir))
    lost = _contact_lost_in_inspect(Path(TRUTH)) if TRUTH else None
    print(f"\nfull on ArduCopter (tuned): max |e| {m['max_abs_error_deg']:.3f} deg, mean "
          f"{m['mean_error_deg']:.3f}, rms {m['rms_error_deg']:.3f}, samples {m['samples']}, "
          f"contact lost {lost}")
    assert m["samples"] > 1000
    assert lost is not True
    assert m["max_abs_error_deg"] <= MAX_ERROR_DEG
