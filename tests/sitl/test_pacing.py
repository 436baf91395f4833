"""The SITL vehicle's wall-clock pacing (`Server.run`) on a simulated clock: each poll moves
the clock by its timeout, so the run is exact and instant whatever the host does.

Issue 16 finding: at 400 Hz the companion skipped 0.0-0.2 % of its samples although it was
never late. When the SITL woke late it caught up by running its ticks back to back, and
every ATTITUDE due in that burst went out at once; the companion, finding two queued,
answers the newest only. ArduPilot's loop runs late instead and sends one.
"""

from __future__ import annotations

import itertools
from typing import Any

from sitl_rig import Peer

from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import MSG_ATTITUDE
from sitl import config as sim_config
from sitl.server import Server, UdpLink
from sitl.sim import SimVehicle

STALL_AT_US = 100_000  # simulated time at which the host stalls the SITL ...
STALL_S = 0.030  # ... for this long: more than the SITL catches up (20 ms), so a burst
ATTITUDE_PERIOD_MS = 2.5  # 400 Hz, as the companion asks for in flight


class SimulatedClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _fly_with_one_stall(lockstep_wait_s: float | None = None) -> list[Any]:
    """0.2 s of wall-clock pacing with one host stall; the ATTITUDEs the companion got."""
    clock = SimulatedClock()
    vehicle = SimVehicle(sim_config.from_mapping({}), 0)
    link = UdpLink("companion", f"udpin:127.0.0.1:{free_udp_port()}", 1, vehicle.tick_us)
    link.intervals[MSG_ATTITUDE] = round(ATTITUDE_PERIOD_MS * 1000)
    stalled = False

    def stall_once(v: SimVehicle) -> None:
        nonlocal stalled
        if not stalled and v.t_us >= STALL_AT_US:
            stalled = True
            clock.now += STALL_S

    server = Server(vehicle, [link], duration_s=0.2, on_tick=stall_once, log=lambda s: None,
                    clock=clock, lockstep_wait_s=lockstep_wait_s)
    real_poll = server.poll

    def poll(timeout: float = 0.0) -> None:
        real_poll(0.0)
        # The wait passes on the simulated clock only, and as any real wait, takes a moment
        # (a clock that stood still at a tick's float edge would never reach it).
        clock.now += max(timeout, 1e-6)

    server.poll = poll  # type: ignore[method-assign]
    companion = Peer(link.sock.getsockname()[1], 1)
    try:
        companion.send(companion.mav.heartbeat_encode(6, 8, 0, 0, 0))
        while not link.peers:  # the link learns its peer from the first packet
            real_poll(0.1)
        server.run()
        return companion.of_type("ATTITUDE")
    finally:
        server.close()
        companion.close()


def test_a_late_sitl_sends_one_attitude_for_its_catch_up_burst() -> None:
    samples = _fly_with_one_stall()
    times = [m.time_boot_ms for m in samples]
    assert len(times) > 40, f"too few samples to judge: {len(times)}"
    gaps = [b - a for a, b in itertools.pairwise(times)]
    burst = [g for g in gaps if g > 4 * ATTITUDE_PERIOD_MS]
    # The burst's 20 ms of simulated time gave one sample at its end; elsewhere every
    # sample came (its time_boot_ms is the estimate's, 2-4 ms apart on the 1 kHz tick).
    assert len(burst) == 1 and burst[0] >= 15, f"ATTITUDE times (ms): {times}"
    assert all(g <= 2 * ATTITUDE_PERIOD_MS for g in gaps if g not in burst), times


def test_a_lockstepped_sitl_still_sends_every_attitude() -> None:
    # Lock-step waits for each answer, so nothing is ever caught up in a burst; before the
    # companion streams (here: never) the SITL must keep sending every sample.
    times = [m.time_boot_ms for m in _fly_with_one_stall(lockstep_wait_s=0.5)]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert len(times) > 60 and max(gaps) <= 2 * ATTITUDE_PERIOD_MS, times
