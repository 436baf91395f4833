"""How fast the SITL vehicle runs, as a multiple of real time. Figures only, no asserts.

    python benchmarks/bench_sitl.py [--seconds S]

1. physics alone (Physics.step at the configured rate), free flight and on the pipe;
2. the whole vehicle headless (physics + estimator + autopilot loop), hovering in GUIDED;
3. the vehicle behind its MAVLink shell with a peer on the companion link, ATTITUDE at
   200 Hz plus the default RC_CHANNELS / SERVO_OUTPUT_RAW / echo streams, as fast as it runs.
Targets: >= 50x real time standalone, >= 10x with MAVLink I/O.

Each figure is simulated seconds per wall second; beside it (cpu) per second of this
process's CPU time, which a shared machine disturbs far less (it is what an idle machine
would give, give or take cache and clock effects).
"""

from __future__ import annotations

import argparse
import socket
import time

from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import CopterMode
from sitl import config as sim_config
from sitl.autopilot import ARMING_DELAY_US
from sitl.config import Resolved
from sitl.physics import Physics
from sitl.server import Server, UdpLink
from sitl.sim import SimVehicle, StartState

TARGET_STANDALONE = 50.0
TARGET_MAVLINK = 10.0


def bench_physics(seconds: float, on_pipe: bool) -> tuple[float, float]:
    res = Resolved.of(sim_config.load())
    p = Physics(res, 0)
    if on_pipe:
        p.place_on_pipe(3.0)
        pwm = (1300, 1310, 1300, 1310)
    else:
        p.place_in_air((0.0, -2.0, 3.0))
        pwm = (1700, 1705, 1702, 1699)
    n = round(seconds / res.dt)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        p.step(pwm)
    return seconds / (time.perf_counter() - t0), seconds / (time.process_time() - c0)


def hovering_vehicle() -> SimVehicle:
    v = SimVehicle(sim_config.load(), 0, StartState("air", position=(0.0, -2.0, 2.0)))
    ap = v.autopilot
    ap.set_mode(int(CopterMode.GUIDED), v.t_us)
    ap.arm(True, v.t_us, force=True)
    ap.armed_at_us -= ARMING_DELAY_US  # armed long ago: every tick flies, none idles
    ap.set_guided_target((0.0, -2.0, 2.0))
    v.spin_up()
    return v


def bench_vehicle(seconds: float) -> tuple[float, float]:
    v = hovering_vehicle()
    n = round(seconds * 1e6 / v.tick_us)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        v.tick()
    return seconds / (time.perf_counter() - t0), seconds / (time.process_time() - c0)


def bench_mavlink(seconds: float) -> tuple[float, float, int]:
    v = hovering_vehicle()
    port = free_udp_port()
    link = UdpLink("companion", f"udpin:127.0.0.1:{port}", 1, v.tick_us)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    # one HEARTBEAT so that the udpin link learns its peer
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    class _Out:
        def write(self, buf: bytes) -> None:
            peer.sendto(buf, ("127.0.0.1", port))

    mavlink2.MAVLink(_Out(), 1, 191).heartbeat_send(18, 8, 0, 0, 0)
    server = Server(v, [link], speedup=1e6, duration_s=seconds, log=lambda s: None)
    server.poll(0.5)
    t0, c0 = time.perf_counter(), time.process_time()
    server.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    received = 0
    peer.setblocking(False)
    try:
        while True:
            peer.recv(65535)
            received += 1
    except BlockingIOError:
        pass
    server.close()
    peer.close()
    return seconds / wall, seconds / cpu, received


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per case")
    ap.add_argument("--repeat", type=int, default=3, help="runs per case (best is shown)")
    args = ap.parse_args()
    s = args.seconds
    rate = sim_config.load().physics.rate_hz
    print(f"SITL benchmark: {s:g} simulated s per case, physics {rate:g} Hz, best of "
          f"{args.repeat}")
    # best of --repeat runs: the machine is shared, the best run is the code's own speed
    r = args.repeat
    fly = [bench_physics(s, on_pipe=False) for _ in range(r)]
    pipe = [bench_physics(s, on_pipe=True) for _ in range(r)]
    veh = [bench_vehicle(s) for _ in range(r)]
    mav = [bench_mavlink(s) for _ in range(r)]

    def best(runs: list) -> str:
        return (f"{max(x[0] for x in runs):7.1f}x real time "
                f"(cpu {max(x[1] for x in runs):6.1f}x)")

    print(f"  physics only, free flight          {best(fly)}")
    print(f"  physics only, on the pipe          {best(pipe)}")
    print(f"  vehicle headless (physics + EKF + autopilot) {best(veh)}   target >= "
          f"{TARGET_STANDALONE:g}x")
    print(f"  vehicle + MAVLink, ATTITUDE 200 Hz {best(mav)}   target >= "
          f"{TARGET_MAVLINK:g}x   ({mav[-1][2]} datagrams reached the peer socket)")


if __name__ == "__main__":
    main()
