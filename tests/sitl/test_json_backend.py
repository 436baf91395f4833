"""The JSON backend for ArduPilot SITL, without ArduPilot: packet parsing, the state it
answers (frames, units, contact forces in the specific force), motor mapping, lockstep over
a real loopback socket, and the command line."""

from __future__ import annotations

import json
import math
import signal
import socket
import struct
import subprocess
import sys
import threading

import pytest

from bimppi_link.processes import free_udp_port
from sitl import config as sim_config
from sitl.json_backend import (
    MAGIC_16,
    MAGIC_32,
    JsonServer,
    JsonWorld,
    PacketError,
    ServoPacket,
    encode_state,
    parse_servo_packet,
)
from sitl.physics import Contact
from sitl.sim import StartState

G = 9.81


def packet(pwm: list[int], count: int = 0, rate: int = 1000, channels: int = 16,
           magic: int | None = None) -> bytes:
    m = magic if magic is not None else (MAGIC_16 if channels == 16 else MAGIC_32)
    pwm = pwm + [0] * (channels - len(pwm))
    return struct.pack(f"<HHI{channels}H", m, rate, count, *pwm)


def world(start: StartState | None = None, **sim: object) -> JsonWorld:
    return JsonWorld(sim_config.from_mapping(sim), 0, start)


def neutral(n: int = 4) -> tuple[int, ...]:
    return (1500,) * n + (0,) * (16 - n)


def run(w: JsonWorld, pwm: tuple[int, ...], frames: int, start: int = 0) -> dict:
    state: dict = {}
    for k in range(frames):
        state = w.handle(ServoPacket(1000, start + k, pwm))
    return state


# --- parsing ----------------------------------------------------------------------------
def test_parses_16_and_32_channel_packets() -> None:
    p16 = parse_servo_packet(packet([1100, 1200, 1300, 1400], count=7, rate=400))
    assert (p16.frame_rate, p16.frame_count, len(p16.pwm)) == (400, 7, 16)
    assert p16.pwm[:5] == (1100, 1200, 1300, 1400, 0)
    p32 = parse_servo_packet(packet([1000] * 20 + [1999], count=2**32 - 1, channels=32))
    assert len(p32.pwm) == 32 and p32.pwm[20] == 1999 and p32.frame_count == 2**32 - 1


@pytest.mark.parametrize(("data", "reason"), [
    (b"", "short"),
    (b"\x1aH\xe8", "short"),
    (packet([1500] * 4)[:-1], "short"),
    (packet([1500] * 4) + b"\x00", "length"),
    (packet([1500] * 4, magic=12345), "magic"),
    (packet([1500] * 4, channels=32, magic=MAGIC_16)[:60], "length"),
    (packet([1500] * 4, rate=0), "rate"),
    (b"\n{\"timestamp\":1}\n", "magic"),
])
def test_bad_packets_name_their_reason(data: bytes, reason: str) -> None:
    with pytest.raises(PacketError) as exc:
        parse_servo_packet(data)
    assert exc.value.reason == reason


# --- the state at rest --------------------------------------------------------------------
def test_at_rest_on_top_of_the_pipe_the_imu_reads_minus_g_and_no_rotation() -> None:
    w = world()
    s = run(w, neutral(), 200)
    assert w.physics.contact == Contact.PIPE
    gyro, accel = s["imu"]["gyro"], s["imu"]["accel_body"]
    assert gyro == pytest.approx([0, 0, 0], abs=1e-9)
    # specific force: the pipe holds the vehicle up, so the accelerometer reads -g on FRD z
    assert accel == pytest.approx([0, 0, -G], abs=1e-6)
    assert s["velocity"] == pytest.approx([0, 0, 0], abs=1e-9)
    # NED: above the floor (D negative), x along the pipe is north
    r = w.res.com_to_axis
    assert s["position"] == pytest.approx([0.0, 0.0, -(1.2 + r)], abs=1e-9)
    assert s["quaternion"] == pytest.approx([1, 0, 0, 0], abs=1e-9)
    assert s["timestamp"] == pytest.approx(0.2)


def test_quaternion_and_frames_follow_ned_frd_when_rolled_and_yawed() -> None:
    # in the air, rolled 30 deg right and heading 90 deg (east) in ArduPilot's sense
    w = world(StartState(where="air", position=(0.0, -2.0, 3.0), yaw_deg=90.0))
    p = w.physics
    p.place_in_air((0.0, -2.0, 3.0), roll=math.radians(30), yaw=-math.pi / 2)
    q = w.state()["quaternion"]
    # ArduPilot's Quaternion(q1..q4).to_euler(): roll 30, pitch 0, yaw 90 deg
    qw, qx, qy, qz = q
    roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    assert math.degrees(roll) == pytest.approx(30)
    assert math.degrees(yaw) == pytest.approx(90)
    assert w.state()["position"] == pytest.approx([0.0, 2.0, -3.0])  # world y -2 = east +2


def test_free_fall_reads_zero_specific_force_and_falls_down_in_ned() -> None:
    w = world(StartState(where="air", position=(0.0, -2.0, 3.0)), pipe={"enabled": False})
    s = run(w, neutral(), 100)
    vd = s["velocity"][2]
    assert vd == pytest.approx(G * 0.1, rel=0.01)  # falling: D grows
    # only the air drag (0.15 N s/m, upward) is felt: specific force -c v / m on FRD z
    assert s["imu"]["accel_body"] == pytest.approx([0, 0, -0.15 * vd / w.physics.m], abs=2e-3)


def test_rolling_on_the_pipe_reports_the_roll_rate_about_body_x() -> None:
    w = world(StartState(phi_deg=30.0), disturbance={"amplitude_rad_s2": 0.0,
                                                     "shift_rad_s2": 0.0},
              pipe={"friction_coefficient": 0.0})
    s = run(w, neutral(), 100)
    p = w.physics
    assert p.contact == Contact.PIPE and p.phi_dot > 0.1  # gravity rolls it off the top
    assert s["imu"]["gyro"] == pytest.approx([p.phi_dot, 0, 0], abs=1e-9)
    # on the pipe the normal force keeps the body z specific force near -(N/m)
    assert s["imu"]["accel_body"][2] < -5.0


def test_thrust_shows_in_the_specific_force_in_flight() -> None:
    w = world(StartState(where="air", position=(0.0, -2.0, 3.0)), pipe={"enabled": False},
              motors={"time_constant_s": 0.0})
    run(w, neutral(), 1)
    s = run(w, (1800, 1800, 1800, 1800) + (0,) * 12, 50, start=1)
    f = sum(w.physics.forces)
    assert f > 0
    assert s["imu"]["accel_body"][2] == pytest.approx(-f / w.physics.m, rel=0.02)


# --- motors -------------------------------------------------------------------------------
def test_servo_outputs_map_to_paper_motors_by_vehicle_output() -> None:
    w = world(StartState(where="air", position=(0.0, -2.0, 3.0)), pipe={"enabled": False},
              motors={"time_constant_s": 0.0})
    run(w, neutral(), 1)  # ESCs see neutral: armed
    o = w.physics.alloc.output_of_motor  # paper motor i -> output o[i] (0-based)
    assert o == (2, 0, 1, 3)  # the shipped paper.yaml: outputs 3, 1, 2, 4
    for motor in range(4):
        pwm = [1500] * 4 + [0] * 12
        pwm[o[motor]] = 1900
        w.handle(ServoPacket(1000, 10 + motor * 10, tuple(pwm)))
        f = w.physics.forces
        assert f[motor] > 0 and all(f[k] == 0 for k in range(4) if k != motor), f
        w.handle(ServoPacket(1000, 11 + motor * 10, neutral()))


def test_an_esc_stays_silent_until_it_has_seen_neutral() -> None:
    w = world(motors={"time_constant_s": 0.0})
    run(w, (1000,) * 4 + (0,) * 12, 10)  # ArduPilot SITL before its outputs are ready
    assert w.physics.forces == [0.0] * 4
    run(w, neutral(), 1, start=10)
    run(w, (1300,) * 4 + (0,) * 12, 1, start=11)
    assert all(f < 0 for f in w.physics.forces)  # armed: 1300 is reverse thrust
    run(w, (0,) * 16, 1, start=12)  # no pulse: the ESC stops and disarms
    run(w, (1300,) * 4 + (0,) * 12, 1, start=13)
    assert w.physics.forces == [0.0] * 4


def test_steps_follow_the_frame_rate() -> None:
    w = world()
    assert w.steps_for(1000) == 1 and w.steps_for(500) == 2 and w.steps_for(400) == 2
    assert w.steps_for(1200) == 1 and w.steps_for(100) == 10
    w.handle(ServoPacket(250, 0, neutral()))
    assert w.physics.t_us == 4000


def test_repeated_frame_is_not_stepped_and_a_restart_resets_the_world() -> None:
    w = world(StartState(phi_deg=40.0), pipe={"friction_coefficient": 0.0})
    run(w, neutral(), 300)
    t = w.physics.t_us
    w.handle(ServoPacket(1000, 299, neutral()))
    assert w.physics.t_us == t and w.counters.duplicates == 1
    phi = w.physics.phi
    assert phi > math.radians(41)
    w.handle(ServoPacket(1000, 0, neutral()))  # ArduPilot restarted
    assert w.counters.restarts == 1
    assert w.physics.t_us == 1000 and w.physics.phi == pytest.approx(math.radians(40), abs=1e-3)


def test_encoded_state_is_one_compact_line_framed_by_newlines() -> None:
    w = world()
    data = encode_state(run(w, neutral(), 3))
    assert data.startswith(b"\n{") and data.endswith(b"}\n") and data.count(b"\n") == 2
    text = data.decode()
    # ArduPilot's parser looks for `"key":value` with no space after the colon
    for key in ("timestamp", "gyro", "accel_body", "position", "velocity", "quaternion"):
        assert f'"{key}":' in text
    assert json.loads(text)["imu"]["accel_body"][2] == pytest.approx(-G)


# --- lockstep over a real socket ------------------------------------------------------------
def test_lockstep_exchange_over_loopback_udp() -> None:
    w = world()
    server = JsonServer(w, "127.0.0.1", 0)
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    ardupilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ardupilot.settimeout(5.0)
    try:
        host, port = server.address
        ardupilot.sendto(b"garbage", (host, port))
        stamps = []
        for count in range(5):
            ardupilot.sendto(packet([1500] * 4, count=count, rate=500), (host, port))
            data, _ = ardupilot.recvfrom(65536)
            lines = [x for x in data.split(b"\n") if x]
            assert len(lines) == 1
            state = json.loads(lines[0])
            stamps.append(state["timestamp"])
            assert state["imu"]["accel_body"] == pytest.approx([0, 0, -G], abs=1e-6)
        assert stamps == pytest.approx([0.002 * (k + 1) for k in range(5)])
        assert w.counters.frames == 5 and w.counters.garbage == {"short": 1}
    finally:
        server.stop = True
        t.join(5)
        server.close()
        ardupilot.close()


# --- command line ---------------------------------------------------------------------------
def test_cli_taken_port_is_exit_2_naming_the_port() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "sitl", "--json-backend", "--json-port",
                            str(port)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert f"127.0.0.1:{port}" in r.stderr and "in use" in r.stderr


def test_cli_serves_a_scenario_start_pose_and_stops_on_sigterm(tmp_path) -> None:
    port = free_udp_port()
    log = tmp_path / "truth.csv"
    p = subprocess.Popen([sys.executable, "-m", "sitl", "--json-backend", "--json-port",
                          str(port), "--scenario", "bottom-top-start", "--truth-log", str(log)],
                         stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None
    lines = [p.stderr.readline(), p.stderr.readline()]
    assert any("only its start pose is used" in x for x in lines), lines
    assert any(f"udp 127.0.0.1:{port}" in x and "start floor" in x for x in lines), lines
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(10)
        for count in range(20):
            s.sendto(packet([1500] * 4, count=count), ("127.0.0.1", port))
            state = json.loads(s.recvfrom(65536)[0])
    # inverted on the floor: body z points up, so the floor's push reads +g on FRD z
    assert state["imu"]["accel_body"][2] == pytest.approx(G, abs=1e-6)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    assert "20 frames" in err
    assert log.read_text().splitlines()[0].startswith("t_s,frame_count,contact")
