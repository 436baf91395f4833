"""The physics core: conservation, equilibrium, eq. 23 equivalence, contacts."""

from __future__ import annotations

import math

import pytest
from sitl_helpers import make_physics, pwm_for_force

from bimppi_link.plant import PipeRotation
from sitl.physics import Contact, ardupilot_euler


def equal_push(phys, push: float) -> tuple[float, ...]:
    """PWM on all four outputs for a total push of `push` N toward the pipe, no torque."""
    p = pwm_for_force(phys, -push / 4)
    return (p, p, p, p)


def test_energy_is_conserved_on_the_pipe_without_torque_or_friction() -> None:
    phys = make_physics()
    phys.place_on_pipe(math.pi - 1.0)
    pwm = equal_push(phys, 1.5 * phys.m * phys.g)  # radial: keeps contact, does no work
    e0 = phys.pipe_energy()
    swing = []
    for _ in range(10_000):  # 10 s of swinging through the bottom
        phys.step(pwm)
        swing.append(phys.phi)
    assert phys.contact == Contact.PIPE
    assert max(swing) - min(swing) > 1.9  # it really swung (about +-1 rad)
    assert phys.pipe_energy() == pytest.approx(e0, abs=1e-7 * abs(e0) + 1e-9)


def test_energy_is_conserved_falling_from_the_top_until_release() -> None:
    phys = make_physics()
    phys.place_on_pipe(0.05)
    e0 = phys.pipe_energy()
    while phys.contact == Contact.PIPE and phys.t_us < 5_000_000:
        phys.step((1500, 1500, 1500, 1500))
        if phys.contact == Contact.PIPE:
            assert phys.pipe_energy() == pytest.approx(e0, rel=1e-8)
    assert phys.contact == Contact.AIR  # phi = 0 is unstable: it tipped and fell off
    assert phys.fall_offs == 1


def test_on_pipe_motion_equals_eq23_rk4_of_the_core_plant() -> None:
    phys = make_physics(seed=7, disturbance={"amplitude_rad_s2": 1.0, "shift_rad_s2": 0.5})
    phys.place_on_pipe(2.5)  # lower half: the push keeps contact over the whole run
    plant = PipeRotation(phys.J, phys.m * phys.g * phys.r)
    # differential reverse thrust: left motors push harder -> a roll torque, push > m g
    base = 1.4 * phys.m * phys.g / 4
    o = phys.alloc.output_of_motor
    forces = [-base - 0.2, -base + 0.2, -base - 0.2, -base + 0.2]  # paper motors 1..4
    pwm = [0.0] * 4
    for i in range(4):
        pwm[o[i]] = pwm_for_force(phys, forces[i])
    pwm_t = tuple(pwm)
    phi, phi_dot = 2.5, 0.0
    for _ in range(3000):
        phys.step(pwm_t)
        torque = sum(r * f for r, f in zip(phys._roll_row, phys.forces, strict=True))
        phi, phi_dot = plant.step_rk4(phi, phi_dot, torque, phys.last_disturbance, phys.dt)
        assert phys.contact == Contact.PIPE
    assert phys.phi == pytest.approx(phi, abs=1e-9)
    assert phys.phi_dot == pytest.approx(phi_dot, abs=1e-9)
    assert abs(phys.phi - 2.5) > 0.1  # it moved


def test_hover_is_an_equilibrium_in_free_flight() -> None:
    phys = make_physics()
    phys.place_in_air((0.0, -2.0, 3.0), yaw=0.4)
    p = pwm_for_force(phys, phys.m * phys.g / 4)
    for _ in range(2000):
        phys.step((p, p, p, p))
    assert phys.contact == Contact.AIR
    assert (phys.px, phys.py, phys.pz) == pytest.approx((0.0, -2.0, 3.0), abs=1e-9)
    assert (phys.wx, phys.wy, phys.wz) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    roll, pitch, yaw = ardupilot_euler(phys.q)
    assert (roll, pitch, yaw) == pytest.approx((0.0, 0.0, -0.4), abs=1e-9)


def test_reaction_torque_follows_the_spin_directions() -> None:
    phys = make_physics()
    phys.place_in_air((0.0, -2.0, 3.0))
    o = phys.alloc.output_of_motor
    hover = phys.m * phys.g / 4
    # more thrust on the CW pair (paper motors 1 and 4): reaction turns the body CCW (+z FLU)
    forces = [hover + 0.3, hover - 0.3, hover - 0.3, hover + 0.3]
    pwm = [0.0] * 4
    for i in range(4):
        pwm[o[i]] = pwm_for_force(phys, forces[i])
    for _ in range(200):
        phys.step(tuple(pwm))
    assert phys.wz > 0.1
    assert abs(phys.wx) < 1e-9 and abs(phys.wy) < 1e-9


def test_motor_lag_is_first_order_with_the_configured_time_constant() -> None:
    phys = make_physics(motors={"time_constant_s": 0.03})
    phys.place_in_air((0.0, -2.0, 3.0))
    target = phys.curve.force_for_pwm(1800)
    for _ in range(30):  # one time constant
        phys.step((1800, 1800, 1800, 1800))
    assert phys.forces[0] / target == pytest.approx(1 - math.exp(-1), abs=1e-3)


def test_deadband_gives_no_thrust() -> None:
    phys = make_physics(motors={"deadband_us": 40})
    phys.place_in_air((0.0, -2.0, 3.0))
    phys.step((1539, 1461, 1539, 1461))
    assert phys.forces == [0.0, 0.0, 0.0, 0.0]


def test_slow_touch_from_above_is_captured_at_the_vehicle_roll() -> None:
    phys = make_physics()
    phys.place_in_air((0.0, 0.005, phys.pipe_z + phys.r + 0.01), roll=math.radians(2))
    phys.vz = -0.3
    for _ in range(200):
        phys.step((1500, 1500, 1500, 1500))
        if phys.contact == Contact.PIPE:
            break
    assert phys.contact == Contact.PIPE
    assert phys.captures == 1
    assert phys.phi == pytest.approx(math.radians(2), abs=1e-3)
    # seated: the centre of mass sits at r from the axis along body z
    assert math.hypot(phys.py - phys.pipe_y, phys.pz - phys.pipe_z) == pytest.approx(phys.r)


def test_fast_touch_is_a_strike_not_a_capture() -> None:
    phys = make_physics()
    phys.place_in_air((0.0, 0.0, phys.pipe_z + phys.r + 0.01))
    phys.vz = -2.0
    for _ in range(50):
        phys.step((1500, 1500, 1500, 1500))
    assert phys.captures == 0
    assert phys.pipe_strikes >= 1
    assert phys.contact == Contact.AIR


def test_misaligned_touch_is_not_captured() -> None:
    phys = make_physics()
    phys.place_in_air((0.0, 0.0, phys.pipe_z + phys.r + 0.005), roll=math.radians(60))
    phys.vz = -0.2
    for _ in range(50):
        phys.step((1500, 1500, 1500, 1500))
    assert phys.captures == 0 and phys.pipe_strikes >= 1


def test_thrust_above_the_weight_takes_off_from_the_pipe_top() -> None:
    phys = make_physics()
    phys.place_on_pipe(0.0)
    p = pwm_for_force(phys, 1.2 * phys.m * phys.g / 4)
    for _ in range(100):
        phys.step((p, p, p, p))
    assert phys.contact == Contact.AIR
    assert phys.vz > 0.0
    assert phys.releases == 1 and phys.fall_offs == 0


def test_too_little_push_at_the_bottom_falls_off() -> None:
    phys = make_physics()
    phys.place_on_pipe(math.pi)
    pwm = equal_push(phys, 0.8 * phys.m * phys.g)
    phys.step(pwm)
    assert phys.contact == Contact.AIR
    assert phys.fall_offs == 1
    z0 = phys.pz
    for _ in range(200):
        phys.step(pwm)
    assert phys.pz < z0  # falling


def test_enough_push_at_the_bottom_holds() -> None:
    phys = make_physics(seed=3, disturbance={"amplitude_rad_s2": 1.0, "shift_rad_s2": 0.0})
    phys.place_on_pipe(math.pi)
    pwm = equal_push(phys, 1.2 * phys.m * phys.g)
    for _ in range(2000):
        phys.step(pwm)
    assert phys.contact == Contact.PIPE
    assert phys.normal_force == pytest.approx(0.2 * phys.m * phys.g, rel=0.05)


def test_normal_force_includes_the_centripetal_term() -> None:
    phys = make_physics()
    phys.place_on_pipe(math.pi)
    phys.phi_dot = 2.0
    pwm = equal_push(phys, 1.5 * phys.m * phys.g)
    phys.step(pwm)
    expected = 1.5 * phys.m * phys.g - phys.m * phys.g - phys.m * phys.r * 4.0
    assert phys.normal_force == pytest.approx(expected, rel=1e-6)


def test_static_friction_holds_a_small_lean_on_top() -> None:
    phys = make_physics(pipe={"friction_coefficient": 0.1})
    phys.place_on_pipe(math.radians(2))
    for _ in range(3000):
        phys.step((1500, 1500, 1500, 1500))
    assert phys.contact == Contact.PIPE and phys.phi == math.radians(2)


def test_a_parked_vehicle_feels_no_disturbance_and_stays_where_friction_holds_it() -> None:
    # The finding: disarmed 2.2 deg off the top (inside the friction cone, 3.8 deg here),
    # the paper's steady disturbance crept the vehicle to 2.9 deg in 30 s and then off the
    # pipe, so the next arming found it on the floor.
    phys = make_physics(pipe={"friction_coefficient": 0.1},
                        disturbance={"amplitude_rad_s2": 1.0, "shift_rad_s2": 0.5})
    phys.place_on_pipe(math.radians(3))
    for _ in range(60_000):  # 60 s
        phys.step((1500, 1500, 1500, 1500))
    assert phys.contact == Contact.PIPE and phys.phi == math.radians(3)
    assert phys.last_disturbance == 0.0
    # with the motors running it is there again, as in the paper
    for _ in range(200):
        phys.step(equal_push(phys, 2.0))
    assert phys.last_disturbance != 0.0


def test_inverted_drop_lands_on_the_top_landing_gear() -> None:
    phys = make_physics()
    phys.place_in_air((0.0, -2.0, 0.4), roll=math.pi)
    for _ in range(1000):
        phys.step((1500, 1500, 1500, 1500))
    assert phys.contact == Contact.FLOOR
    assert phys.floor_inverted
    assert phys.pz == pytest.approx(phys.floor_z + phys.h_top)
    assert phys.crashes == 0
    assert abs(ardupilot_euler(phys.q)[0]) == pytest.approx(math.pi)


def test_floor_lift_off_needs_more_than_the_weight() -> None:
    phys = make_physics()
    phys.place_on_floor(0.0, -2.0)
    p_low = pwm_for_force(phys, 0.9 * phys.m * phys.g / 4)
    for _ in range(200):
        phys.step((p_low,) * 4)
    assert phys.contact == Contact.FLOOR
    p_high = pwm_for_force(phys, 1.1 * phys.m * phys.g / 4)
    for _ in range(200):
        phys.step((p_high,) * 4)
    assert phys.contact == Contact.AIR and phys.pz > phys.floor_z + phys.h_bottom


def test_same_seed_same_run_other_seed_differs() -> None:
    def run(seed: int) -> float:
        phys = make_physics(seed=seed, disturbance={"amplitude_rad_s2": 1.0,
                                                    "shift_rad_s2": 0.5})
        phys.place_on_pipe(math.pi)
        pwm = equal_push(phys, 1.3 * phys.m * phys.g)
        for _ in range(2000):
            phys.step(pwm)
        return phys.phi

    assert run(1) == run(1)
    assert run(1) != run(2)


# --- the 3D ESC's reversal ------------------------------------------------------------------
LAG_S = 0.03
REVERSAL_S = 0.1


def motor_run(reversal_s: float, pwm_steps: list[tuple[int, int]]) -> list[float]:
    """Motor 1's thrust (N) after each 1 ms step, for (pwm on every output, steps) segments."""
    phys = make_physics(motors={"time_constant_s": LAG_S, "reversal_s": reversal_s})
    phys.place_in_air((0.0, -2.0, 50.0))  # far from everything: only the motors matter
    thrust = []
    for pwm, steps in pwm_steps:
        for _ in range(steps):
            phys.step((pwm, pwm, pwm, pwm))
            thrust.append(phys.forces[0])
    return thrust


def first_at_or_beyond(series: list[float], level: float, start: int) -> int:
    """Steps after `start` until the series first reaches `level` (toward its sign)."""
    for k, value in enumerate(series[start:], start=1):
        if value * math.copysign(1.0, level) >= abs(level):
            return k
    raise AssertionError(f"never reached {level}")


def test_a_reversal_costs_the_configured_time() -> None:
    hold = 500  # steps of forward thrust: the lag has settled
    thrust = motor_run(REVERSAL_S, [(1700, hold), (1300, 1000)])
    target = make_physics().curve.force_for_pwm(1300)
    reversed_part = thrust[hold:]
    steps_to_stop = round(REVERSAL_S * 1000)
    # It spins down first: no reverse thrust at all until it has stopped ...
    assert all(f >= 0.0 for f in reversed_part[:steps_to_stop])
    assert reversed_part[steps_to_stop - 2] < 0.05 * thrust[hold - 1]  # ... nearly still
    # ... then it starts from standstill: half the new thrust after the reversal time plus
    # the lag's half-rise time (to one physics step).
    half = first_at_or_beyond(thrust, target / 2, hold)
    assert half / 1000 == pytest.approx(REVERSAL_S + LAG_S * math.log(2), abs=0.002)
    # Without the reversal model the thrust passes through zero at the lag alone.
    plain = motor_run(0.0, [(1700, hold), (1300, 1000)])
    plain_half = first_at_or_beyond(plain, target / 2, hold)
    assert plain_half / 1000 == pytest.approx(LAG_S * math.log(4), abs=0.002)


def test_a_change_on_the_same_side_costs_no_reversal_time() -> None:
    segments = [(1300, 300), (1420, 300), (1100, 300)]  # reverse, less reverse, full reverse
    assert motor_run(REVERSAL_S, segments) == motor_run(0.0, segments)


def test_asked_back_before_it_stopped_the_motor_just_speeds_up_again() -> None:
    phys = make_physics(motors={"time_constant_s": LAG_S, "reversal_s": REVERSAL_S})
    phys.place_in_air((0.0, -2.0, 50.0))
    for pwm, steps in [(1700, 300), (1300, 40), (1700, 300)]:  # 40 ms of reverse: too short
        for _ in range(steps):
            phys.step((pwm, pwm, pwm, pwm))
            assert phys.forces[0] > 0.0
    assert phys.reversals == 0
    assert phys.forces[0] == pytest.approx(phys.curve.force_for_pwm(1700), rel=1e-3)


def test_each_completed_reversal_is_counted() -> None:
    phys = make_physics(motors={"time_constant_s": LAG_S, "reversal_s": REVERSAL_S})
    phys.place_in_air((0.0, -2.0, 50.0))
    for pwm in (1700, 1300, 1700):
        for _ in range(300):
            phys.step((pwm, pwm, pwm, pwm))
    assert phys.reversals == 2 * 4  # twice, on each of the four motors
    assert phys.spin == [1, 1, 1, 1]
