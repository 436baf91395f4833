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

from bimppi_link.protocol import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_PLAN_START,
    MAV_RESULT_ACCEPTED,
    PlanKind,
    Regime,
)
from bimppi_link.run_metrics import read_all_samples, tracking_metrics
from sitl.truthlog import last_contact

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

    def arm(self, arm: bool = True, force: bool = False, patience_s: float = 20.0) -> None:
        """Ask until accepted, a second between refusals: a disarm right after a landing
        is refused until the land detector has confirmed it (about a second)."""
        end = time.monotonic() + patience_s
        while time.monotonic() < end:
            self.conn.mav.command_long_send(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            1 if arm else 0, 21196 if force else 0, 0, 0, 0,
                                            0, 0)
            m = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            if m is not None and m.command == MAV_CMD_COMPONENT_ARM_DISARM:
                if m.result == MAV_RESULT_ACCEPTED:
                    return
                time.sleep(1.0)
        raise AssertionError(f"ArduCopter did not {'arm' if arm else 'disarm'} within "
                             f"{patience_s:g} s")

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2)
        self.conn.close()


def _contacts(truth: Path) -> list[str]:
    """The backend's true contact state, one entry per logged row (it logs no mode)."""
    if not truth.is_file():
        return []
    with truth.open(newline="") as fh:
        return [r["contact"] for r in csv.DictReader(fh)]


def _fly_plan(session_factory, kind: PlanKind, done_text: str):  # type: ignore[no-untyped-def]
    """Arm, enter I, raise the pilot's collective, run the plan; returns (session, pilot)
    with the plan complete and the vehicle still in I."""
    if not PILOT_URL:
        pytest.skip("BIMPPI_AUTOPILOT_GCS_URL not set: the ArduPilot harness provides the "
                    "pilot's link")
    pilot = Pilot(PILOT_URL)
    try:
        pilot.start()
        s = session_factory(autopilot_url=autopilot_url(), vehicle_config=str(TUNED))
        assert s.wait_node_up(), s.node.tail()
        pilot.arm()
        result, why = s.request_regime(Regime.I, timeout=s.wall(30))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.gcs.wait_text("node", "contact push reached", s.wall(20)), s.node.tail()
        pilot.throttle = RC_PUSH  # in I the stick is the HOLD collective, not a climb
        time.sleep(1.0)
        result, why = s.gcs.until_accepted(MAV_CMD_PLAN_START, int(kind), 6.0, 1,
                                           timeout=s.wall(10))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.gcs.wait_text("node", done_text, s.wall(80)), s.node.tail()
    except BaseException:
        pilot.close()
        raise
    return s, pilot


def _report(s, name: str) -> dict:  # type: ignore[no-untyped-def, type-arg]
    """Tracking figures; asserts the vehicle never left the pipe so far (it starts on it
    and the whole inspection happens on it)."""
    time.sleep(1.5)  # the companion flushes its logs once a second
    m = tracking_metrics(read_all_samples(s.log_dir))
    contacts = _contacts(Path(TRUTH)) if TRUTH else []
    lost = sorted(set(contacts) - {"pipe"})
    print(f"\n{name} on ArduCopter (tuned): max |e| {m['max_abs_error_deg']:.3f} deg, mean "
          f"{m['mean_error_deg']:.3f}, rms {m['rms_error_deg']:.3f}, samples {m['samples']}, "
          f"truth rows {len(contacts)}, contact other than pipe: {lost or 'never'}")
    assert contacts, "no truth log from the JSON backend"
    assert not lost, f"the vehicle left the pipe: {lost}"
    return m


@ardupilot
def test_full_perimeter_on_ardupilot(session_factory) -> None:  # type: ignore[no-untyped-def]
    s, pilot = _fly_plan(session_factory, PlanKind.FULL_PERIMETER, "PLAN: full complete")
    try:
        pilot.throttle = 1000  # before N: in STABILIZE the stick is a climb again
        time.sleep(0.5)
        result, why = s.request_regime(Regime.N, timeout=s.wall(15))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.wait_regime(Regime.N, s.wall(10))
        m = _report(s, "full")
        pilot.arm(False)  # landed on the pipe in N: leave the vehicle as it was found
    finally:
        pilot.close()
    assert m["samples"] > 1000
    assert m["max_abs_error_deg"] <= MAX_ERROR_DEG


@ardupilot
def test_top_to_bottom_then_reverse_flight_to_the_floor_on_ardupilot(session_factory
                                                                    ) -> None:  # type: ignore[no-untyped-def]
    s, pilot = _fly_plan(session_factory, PlanKind.TOP_TO_BOTTOM, "PLAN: top-bottom complete")
    try:
        m = _report(s, "top-bottom")
        # Hanging under the pipe: the companion hands over to REVERSE with the pilot's push.
        result, why = s.request_regime(Regime.R, timeout=s.wall(15))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.wait_regime(Regime.R, s.wall(15)), s.node.tail()
        # REVERSE: less push and the vehicle leaves the pipe inverted. ArduCopter's REVERSE
        # still holds it against the pipe at 1450 (its stick-to-thrust differs from the SITL
        # vehicle's stabilize): the pilot goes lower.
        pilot.throttle = 1300
        end = time.monotonic() + s.wall(20)
        while TRUTH and last_contact(Path(TRUTH)) == "pipe" and time.monotonic() < end:
            time.sleep(0.1)
        left_pipe = last_contact(Path(TRUTH)) if TRUTH else None
        # then keeps that stick: a slow descent on the top landing gear
        seen = []
        while TRUTH and time.monotonic() < end:
            seen.append(last_contact(Path(TRUTH)))
            if seen[-1] == "floor":
                break
            time.sleep(0.1)
        on_floor = bool(seen) and seen[-1] == "floor"
        pilot.throttle = 1000
        time.sleep(1.0)
        # Landed inverted on the floor: the patched land detector measures REVERSE's lean
        # from inverted, so a normal disarm (retried while it confirms the landing) is
        # accepted, as after any landing. Only if it is not, the kill, to leave it safe.
        try:
            pilot.arm(False)
            disarmed_normally = True
        except AssertionError:
            disarmed_normally = False
            pilot.arm(False, force=True)
    finally:
        pilot.close()
    assert m["max_abs_error_deg"] <= MAX_ERROR_DEG
    assert disarmed_normally, "ArduCopter refused a normal disarm after the inverted landing"
    assert on_floor, (f"did not land on the floor in REVERSE (after the pipe: {left_pipe}; "
                      f"last seen {seen[-5:]})")
