"""The JSON backend with the real firmware: ArduCopter boots on it and believes what the
backend says: resting level on top of the pipe, roll and rates ~0, the accelerometer
reading -1 g on body z."""

from __future__ import annotations

import csv
import os
import time

import pytest
from ardupilot_harness import ArduPilotSitl

os.environ.setdefault("MAVLINK20", "1")


@pytest.mark.ardupilot
def test_ardupilot_sees_the_vehicle_resting_on_the_pipe(ardupilot_sitl: ArduPilotSitl) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(ardupilot_sitl.url, source_system=1,
                                      source_component=191)
    try:
        got: dict[str, object] = {}
        deadline = time.monotonic() + 60
        asked = 0.0
        while len(got) < 2 and time.monotonic() < deadline:
            if time.monotonic() - asked > 2:
                asked = time.monotonic()
                for msg_id in (30, 26):  # ATTITUDE, SCALED_IMU
                    conn.mav.command_long_send(1, 1, 511, 0, msg_id, 50_000, 0, 0, 0, 0, 0)
            m = conn.recv_match(type=["ATTITUDE", "SCALED_IMU"], blocking=True, timeout=0.5)
            if m is not None:
                got[m.get_type()] = m
        assert set(got) == {"ATTITUDE", "SCALED_IMU"}, f"only {sorted(got)} arrived"
        att, imu = got["ATTITUDE"], got["SCALED_IMU"]
        assert abs(att.roll) < 0.05 and abs(att.pitch) < 0.05, (att.roll, att.pitch)
        assert max(abs(att.rollspeed), abs(att.pitchspeed), abs(att.yawspeed)) < 0.05
        assert abs(imu.zacc + 1000) < 50, imu.zacc  # mG: -1 g on body z (FRD) at rest
        assert abs(imu.xacc) < 50 and abs(imu.yacc) < 50
    finally:
        conn.close()
    rows = list(csv.DictReader(ardupilot_sitl.truth_log.open()))
    assert rows and rows[-1]["contact"] == "pipe"
