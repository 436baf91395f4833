"""On-line identification in the companion's inspection loop (issue 14): with
`adaptive.online` the loop feeds the estimator every sample in I, the pipeline flies the
controller re-scheduled from it, and the estimate follows the loop's resets."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import pytest

from bimppi_link import config
from bimppi_link.adaptation import Adaptation
from bimppi_link.control.adaptive import AdaptiveIntegralSdreController
from bimppi_link.events import Guard, PersistEstimate, Say
from bimppi_link.identify import PlantParameters
from bimppi_link.inspection_loop import AttitudeSample, Frame, InspectionLoop
from bimppi_link.link import settings as companion_settings
from bimppi_link.modes import State
from bimppi_link.plant import wrap_pi
from bimppi_link.protocol import (
    AUTOPILOT_CONTRACT_VERSION,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_ESTIMATE_RESET,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_START,
    MAV_RESULT_DENIED,
    CopterMode,
    EchoState,
    EstimateValue,
)
from bimppi_link.sim.perturbed import TruePlant, _step_world

ADAPTIVE = config.load("adaptive")
COLD = dataclasses.replace(ADAPTIVE, adaptive=dataclasses.replace(ADAPTIVE.adaptive,
                                                                  keep_across_entries=False))
SETTINGS = companion_settings.load()
INSPECT, STAB = int(CopterMode.INSPECT), int(CopterMode.STABILIZE)
DT = 0.005
MOTOR_LAG_S = 0.03


class World:
    """Plays the autopilot and a vehicle on a pipe with known parameters to one loop:
    200 Hz ATTITUDE of the true state, the frames' torque through a motor lag."""

    def __init__(self, loop: InspectionLoop, plant: TruePlant) -> None:
        self.loop, self.plant = loop, plant
        self.phi = self.rate = self.torque = 0.0
        self.boot_ms, self.usec = 10_000, 1_000_000
        self.dynamic = False  # the vehicle moves only once it is pressed on in I
        self.roll_override: float | None = None
        self.plan_errors: list[float] = []  # rad, phi - ref of the samples in I-PLAN
        self.send: Callable[[Frame], object] | None = None  # the loop's send, if any
        self.frames: list[Frame] = []

    def sample(self, n: int = 1) -> None:
        alpha = 1.0 - math.exp(-DT / MOTOR_LAG_S)
        for _ in range(n):
            self.boot_ms += 5
            self.usec += 5000
            roll = wrap_pi(self.phi) if self.roll_override is None else self.roll_override
            step = self.loop.attitude(AttitudeSample(self.boot_ms, roll, self.rate, self.usec),
                                      self.send)
            if step.frame is not None:
                self.frames.append(step.frame)
            if step.state is State.PLAN and step.setpoint is not None:
                self.plan_errors.append(step.phi - step.setpoint.ref)
            if not self.dynamic:
                continue
            applied = step.frame.torque if step.frame is not None else self.torque
            self.torque += alpha * (applied - self.torque)
            push = self.loop.machine.push(self.boot_ms / 1000.0)
            self.phi, self.rate = _step_world(self.plant, self.phi, self.rate, self.torque,
                                              0.0, push, DT)

    def enter_i(self) -> None:
        loop = self.loop
        loop.heartbeat(STAB, True)
        loop.rc_channels(1900)
        loop.echo(0, [0.0] * 7 + [float(AUTOPILOT_CONTRACT_VERSION)], EchoState.NOT_INSPECTING)
        self.sample(120)
        decision, _ = loop.command(MAV_CMD_DO_SET_MODE, 1, 2, 0, fresh=True)
        assert decision is not None and decision.accepted, decision
        self.sample(10)
        loop.heartbeat(INSPECT, True)
        self.dynamic = True
        self.sample(int((ADAPTIVE.inspection.collective_ramp_s + 0.5) / DT))
        assert loop.machine.state is State.I

    def full_perimeter(self, rate_deg_s: float = 6.0) -> float:
        """Fly it; returns its max |phi - ref|, deg."""
        self.plan_errors = []
        decision, _ = self.loop.command(MAV_CMD_PLAN_START, 0, rate_deg_s, 1, fresh=True)
        assert decision is not None and decision.accepted, decision
        while self.loop.machine.state is State.PLAN:
            self.sample(200)
        return math.degrees(max(abs(e) for e in self.plan_errors))

    def leave_i(self) -> None:
        """Back to N on top (as after a plan), the vehicle then at rest off our frames."""
        loop = self.loop
        self.sample(int(0.6 / DT))
        decision, _ = loop.command(MAV_CMD_DO_SET_MODE, 1, 0, 0, fresh=True)
        assert decision is not None and decision.accepted, decision
        self.sample(int((ADAPTIVE.inspection.collective_ramp_s + 0.2) / DT))
        assert loop.machine.state is State.EXIT
        loop.heartbeat(STAB, True)
        self.dynamic, self.rate, self.torque = False, 0.0, 0.0
        self.sample(10)
        assert loop.machine.state is State.N


def perturbed() -> TruePlant:
    return TruePlant.from_config(ADAPTIVE, payload_kg=0.3, payload_offset_m=0.03,
                                 friction_scale=2.0)


def adapted_loop(cfg: config.Config = ADAPTIVE) -> tuple[InspectionLoop, Adaptation]:
    loop = InspectionLoop.build(cfg, SETTINGS)
    assert loop.adaptation is not None
    return loop, loop.adaptation


def test_only_a_configuration_that_says_so_adapts() -> None:
    assert InspectionLoop.build(config.load("tuned"), SETTINGS).adaptation is None
    loop, adaptation = adapted_loop()
    assert loop.pipeline.controller is adaptation.controller
    assert isinstance(adaptation.controller, AdaptiveIntegralSdreController)
    # A controller asked for by name is flown as it is configured.
    assert InspectionLoop.build(ADAPTIVE, SETTINGS, controller_kind="pid").adaptation is None


@pytest.fixture(scope="module")
def flown() -> tuple[World, Adaptation]:
    loop, adaptation = adapted_loop()
    world = World(loop, perturbed())
    world.enter_i()
    world.full_perimeter()
    return world, adaptation


def test_the_estimate_converges_on_the_true_load_over_a_perimeter(
        flown: tuple[World, Adaptation]) -> None:
    world, adaptation = flown
    truth = world.plant
    e = adaptation.estimate
    assert e.trusted[1] and e.trusted[2], e  # the gravity terms
    g_true = abs(truth.gravity_moment)
    assert e.used.gravity_moment == pytest.approx(g_true, rel=0.05)
    assert e.used.friction_arm_m == pytest.approx(
        truth.friction_coefficient * truth.pipe_radius_m, rel=0.15)
    # What the controller needs is the torque the load takes along the turn. (The centre of
    # mass's offset alone is not identifiable: the estimator's normal force uses the
    # configured m g, so the payload's extra friction k m_p g cos(phi) reads as gravity.)
    push, weight = world.loop.pipeline.contact_push, ADAPTIVE.vehicle.weight_n
    nominal = Adaptation(ADAPTIVE).estimate.used

    def modelled(p: PlantParameters, phi: float) -> float:
        return -p.gravity_moment * math.sin(phi + p.com_offset_rad) \
            + p.coulomb_nm(push + weight * math.cos(phi))

    def true_torque(phi: float) -> float:
        normal = push + truth.mass_kg * truth.gravity_m_s2 * math.cos(phi + truth.com_offset_rad)
        return -g_true * math.sin(phi + truth.com_offset_rad) \
            + truth.friction_coefficient * truth.pipe_radius_m * normal

    angles = [math.radians(a) for a in range(0, 360, 5)]
    err = max(abs(modelled(e.used, a) - true_torque(a)) for a in angles)
    err_nominal = max(abs(modelled(nominal, a) - true_torque(a)) for a in angles)
    assert err < 0.05 * g_true and err < 0.2 * err_nominal, (err, err_nominal)
    assert adaptation.controller.gravity_compensation  # flying the re-scheduled law
    # Reported with the names of protocol.py, with the same numbers.
    values = dict(adaptation.named_values())
    assert values[EstimateValue.MGR] == pytest.approx(e.used.gravity_moment)
    assert values[EstimateValue.GRAVITY] == 1.0
    assert int(values[EstimateValue.TRUSTED]) & 0b110 == 0b110


def test_a_hold_keeps_the_estimate_and_restarts_the_filters(
        flown: tuple[World, Adaptation]) -> None:
    world, adaptation = flown
    before = adaptation.estimate
    loop = world.loop
    version = float(AUTOPILOT_CONTRACT_VERSION)
    loop.echo(0, [0.0] * 7 + [version], EchoState.ACTIVE)
    loop.echo(0, [0.0] * 7 + [version], EchoState.HOLD)
    loop.echo(0, [0.0] * 7 + [version], EchoState.ACTIVE)
    assert adaptation.estimator._filt is None  # the filters start again from the next sample
    assert adaptation.estimate.used == before.used and adaptation.estimate.samples == \
        before.samples


@pytest.fixture(scope="module")
def two_entries() -> tuple[World, Adaptation, float, float]:
    """A perimeter, back to N, into I again and a second perimeter, the load kept across
    the entry: (world, adaptation, max |e| of the first plan, of the second), deg."""
    assert ADAPTIVE.adaptive.keep_across_entries  # as shipped
    loop, adaptation = adapted_loop()
    world = World(loop, perturbed())
    world.enter_i()
    cold = world.full_perimeter()
    world.leave_i()
    world.enter_i()
    # Until the gear breaks free the configured law flies (Adaptation.entered_i).
    kept = adaptation.estimate.trusted[1:3] == (True, True)
    assert kept and not adaptation.controller.gravity_compensation
    return world, adaptation, cold, world.full_perimeter()


def test_an_entry_into_i_keeps_the_learned_load_and_flies_it_better(
        two_entries: tuple[World, Adaptation, float, float]) -> None:
    _, adaptation, cold, warm = two_entries
    e = adaptation.estimate
    assert e.trusted[1] and e.trusted[2] and adaptation.controller.gravity_compensation
    # The second plan starts with the gravity and friction the first one learned.
    assert warm < 0.8 * cold, (cold, warm)


def test_without_keep_across_entries_an_entry_starts_from_the_configured_model() -> None:
    loop, adaptation = adapted_loop(COLD)
    world = World(loop, perturbed())
    adaptation.estimator.samples = 10_000  # as if it had flown before
    world.enter_i()
    assert adaptation.estimate.samples < 10_000 and not any(adaptation.estimate.trusted)


def test_the_reset_is_refused_in_a_plan_and_forgets_the_load_in_i(
        two_entries: tuple[World, Adaptation, float, float]) -> None:
    world, adaptation, _, _ = two_entries
    loop = world.loop
    learned = adaptation.estimate
    decision, _ = loop.command(MAV_CMD_PLAN_START, 0, 6.0, 1, fresh=True)
    assert decision is not None and decision.accepted
    world.sample(400)
    decision, events = loop.command(MAV_CMD_ESTIMATE_RESET, 0, 0, 0, fresh=True)
    assert decision is not None and decision.result == MAV_RESULT_DENIED and not events
    assert decision.guard is Guard.PLAN and "abort it or let it end" in decision.why
    assert adaptation.estimate.samples >= learned.samples  # still learning, not reset
    decision, _ = loop.command(MAV_CMD_PLAN_ABORT, 0, 0, 0, fresh=True)
    assert decision is not None and decision.accepted and loop.machine.state is State.I
    decision, events = loop.command(MAV_CMD_ESTIMATE_RESET, 0, 0, 0, fresh=True)
    assert decision is not None and decision.accepted
    assert any(isinstance(ev, PersistEstimate) for ev in events)
    assert any(isinstance(ev, Say) and ev.text.startswith("ESTIMATE: reset") for ev in events)
    e = adaptation.estimate
    assert e.samples == 0 and not any(e.trusted) and not adaptation.controller.gravity_compensation
    assert e.used == Adaptation(ADAPTIVE).estimate.used
    assert loop.resume_state().estimate is None  # nothing learned: nothing to keep


def test_the_reset_is_refused_where_nothing_is_identified() -> None:
    loop = InspectionLoop.build(config.load("tuned"), SETTINGS)
    decision, events = loop.command(MAV_CMD_ESTIMATE_RESET, 0, 0, 0, fresh=True)
    assert decision is not None and decision.guard is Guard.ESTIMATE and not events
    assert "adaptive.online" in decision.why


def test_without_excitation_or_with_nan_samples_the_configured_law_stays() -> None:
    loop, adaptation = adapted_loop()
    world = World(loop, perturbed())
    world.enter_i()
    for _ in range(10):  # 10 s at rest in I, with a burst of NaN angles every second
        world.sample(190)
        world.roll_override = math.nan
        world.sample(10)
        world.roll_override = None
    e = adaptation.estimate
    assert not any(e.trusted) and e.samples == 0
    assert not adaptation.controller.gravity_compensation
    nominal = Adaptation(ADAPTIVE).estimate.used
    assert e.used == nominal


def test_the_loop_hands_the_friction_flown_with_to_its_delay_predictor() -> None:
    loop, adaptation = adapted_loop()
    predictor = loop.pipeline.predictor
    assert predictor is not None and adaptation.predictor is predictor
    World(loop, perturbed()).enter_i()
    push = ADAPTIVE.inspection.contact_margin * ADAPTIVE.vehicle.weight_n
    expected = adaptation.estimate.used.friction_arm_m * (push + ADAPTIVE.vehicle.weight_n)
    assert predictor.coulomb_nm == pytest.approx(expected, rel=0.01)  # on top, in I
    adaptation.reset()
    assert predictor.coulomb_nm == 0.0
    tuned = InspectionLoop.build(config.load("tuned"), SETTINGS)
    assert tuned.pipeline.predictor is not None and tuned.pipeline.predictor.coulomb_nm == 0.0
