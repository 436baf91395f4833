"""learned.py and its rules: the estimate is kept across entries and restarts only under
the configuration it was learned under; a file's estimate is checked before it is flown."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.adaptation import Adaptation
from bimppi_link.events import Say
from bimppi_link.identify import EstimatorState
from bimppi_link.inspection_loop import InspectionLoop, ResumeState
from bimppi_link.learned import LearnedEstimate, difference, from_mapping, to_mapping
from bimppi_link.link import settings as companion_settings

CFG = config.load("adaptive")
DT = 0.005


def flown(cfg: config.Config = CFG, degrees: float = 120.0) -> Adaptation:
    """An adaptation that has learned from a steady turn of `degrees` from the top."""
    adaptation = Adaptation(cfg)
    push = cfg.inspection.contact_margin * cfg.vehicle.weight_n
    rate, phi = math.radians(6.0), 0.0
    for _ in range(int(math.radians(degrees) / rate / DT)):
        tau = -1.5 * math.sin(phi + 0.03) + 0.012 * (push + cfg.vehicle.weight_n * math.cos(phi))
        adaptation.estimator.update(phi, rate, tau, push, DT)
        phi += rate * DT
    adaptation.estimate = adaptation.estimator.estimate()
    adaptation.controller.set_model(adaptation.estimate)
    return adaptation


def through_json(learned: LearnedEstimate) -> LearnedEstimate:
    return from_mapping(json.loads(json.dumps(to_mapping(learned))))


def test_nothing_learned_nothing_kept() -> None:
    assert Adaptation(CFG).learned() is None


def test_kept_under_the_same_configuration_it_flies_the_same_model() -> None:
    before = flown()
    learned = before.learned()
    assert learned is not None
    after = Adaptation(CFG)
    assert after.keep(through_json(learned)) is None
    assert after.estimate.used == before.estimate.used
    assert after.estimate.trusted == before.estimate.trusted
    assert after.estimate.samples == before.estimate.samples
    assert after.controller.gravity_compensation and before.controller.gravity_compensation
    assert after.estimator.excitation == pytest.approx(before.estimator.excitation)


@pytest.mark.parametrize(("change", "named"), [
    (lambda c: dataclasses.replace(c, vehicle=dataclasses.replace(c.vehicle, mass_kg=1.3454)),
     "vehicle.mass_kg: 1.0454 then, 1.3454 now"),
    (lambda c: dataclasses.replace(c, vehicle=dataclasses.replace(
        c.vehicle, com_to_pipe_axis_m=0.14)), "vehicle.com_to_pipe_axis_m"),
    (lambda c: dataclasses.replace(c, adaptive=dataclasses.replace(c.adaptive,
                                                                   friction_arm_m=0.016)),
     "prior.friction_arm_m"),
    (lambda c: dataclasses.replace(c, adaptive=dataclasses.replace(c.adaptive,
                                                                   forgetting=0.999)),
     "estimator.forgetting"),
])
def test_another_vehicle_pipe_or_prior_discards_it(change, named) -> None:
    learned = flown().learned()
    assert learned is not None
    other = Adaptation(change(CFG))
    why = other.keep(through_json(learned))
    assert why is not None and named in why, why
    assert other.estimate.samples == 0 and not any(other.estimate.trusted)


def test_the_controller_weights_do_not_discard_it() -> None:
    learned = flown().learned()
    assert learned is not None
    retuned = dataclasses.replace(CFG, adaptive=dataclasses.replace(CFG.adaptive, q11=5.0))
    assert Adaptation(retuned).keep(through_json(learned)) is None


def test_difference_names_the_first_key() -> None:
    assert difference({"a": {"b": [1, 2]}}, {"a": {"b": [1, 2]}}) is None
    assert difference({"a": {"b": [1, 2]}}, {"a": {"b": [1, 3]}}) == "a.b[1]: 2 then, 3 now"
    assert difference({"a": 1}, {}) == "a: 1 then, not set now"
    assert difference({"a": [1]}, {"a": [1, 2]}) == "a: [1] then, [1, 2] now"


def good_mapping() -> dict:
    learned = flown().learned()
    assert learned is not None
    return json.loads(json.dumps(to_mapping(learned)))


@pytest.mark.parametrize(("spoil", "named"), [
    (lambda m: m.pop("theta"), "estimate.theta: missing"),
    (lambda m: m.update(theta=[0.0] * 4), "estimate.theta: must be 5"),
    (lambda m: m.update(theta=["x"] * 5), "estimate.theta: must be numbers"),
    (lambda m: m["covariance"][0].__setitem__(1, 5.0), "estimate.covariance: must be "
                                                       "symmetric"),
    (lambda m: m.update(gram=[[-1.0, 0, 0], [0, 1, 0], [0, 0, 1]]), "estimate.gram: must be "
                                                                   "symmetric"),
    (lambda m: m.update(residual_var=-1.0), "estimate.residual_var"),
    (lambda m: m.update(residual_var=True), "estimate.residual_var"),
    (lambda m: m.update(samples=1.5), "estimate.samples"),
    (lambda m: m.update(friction_seed=-0.1), "estimate.friction_seed"),
    (lambda m: m.update(under=[1]), "estimate.under"),
])
def test_a_bad_estimate_is_refused_naming_the_field(spoil, named) -> None:
    m = good_mapping()
    spoil(m)
    with pytest.raises(ValueError, match=r"^" + named.replace("(", r"\(").replace("[", r"\[")):
        from_mapping(m)


def test_restore_refuses_a_bad_state_and_changes_nothing() -> None:
    adaptation = flown()
    est = adaptation.estimator
    before = est.state()
    bad = dataclasses.replace(before, theta=(math.nan,) * 5)
    with pytest.raises(ValueError, match="theta: must be finite"):
        est.restore(bad)
    assert est.state() == before


psd = st.lists(st.floats(-3.0, 3.0), min_size=25, max_size=25).map(
    lambda v: (lambda a: a @ a.T)(np.array(v).reshape(5, 5)))


@settings(max_examples=40, deadline=None)
@given(theta=st.lists(st.floats(-5.0, 5.0), min_size=5, max_size=5), p=psd,
       g=st.lists(st.floats(-3.0, 3.0), min_size=9, max_size=9),
       residual=st.floats(1e-9, 10.0), samples=st.integers(0, 10**7),
       seed=st.one_of(st.none(), st.floats(0.0, 0.05)))
def test_any_estimator_state_survives_the_file_and_is_restored_bounded(theta, p, g, residual,
                                                                      samples, seed):
    gram = (lambda a: a @ a.T)(np.array(g).reshape(3, 3))
    state = EstimatorState(tuple(theta), tuple(map(tuple, p)), residual,
                           tuple(map(tuple, gram)), samples, seed)
    learned = LearnedEstimate(state, Adaptation(CFG).under)
    assert through_json(learned) == learned  # floats exactly, through JSON
    adaptation = Adaptation(CFG)
    assert adaptation.keep(learned) is None
    e = adaptation.estimator
    assert np.all(np.isfinite(e.theta)) and np.trace(e.p) <= e.settings.max_trace * (1 + 1e-9)
    assert 0.0 <= adaptation.estimate.used.friction_arm_m <= e.settings.max_friction_arm_m


def test_the_loop_keeps_a_saved_estimate_and_says_so() -> None:
    learned = flown().learned()
    settings_ = companion_settings.load()
    loop = InspectionLoop.build(CFG, settings_)
    loop.resume_from(ResumeState(None, None, None, False, None, None, learned))
    assert loop.adaptation is not None and loop.adaptation.estimate.samples > 0
    texts = [e.text for e in loop.machine.events if isinstance(e, Say)]
    assert any(t.startswith("ESTIMATE: kept from the last run: m g r") for t in texts), texts
    assert loop.resume_state().estimate == loop.adaptation.learned()
    heavier = dataclasses.replace(CFG, vehicle=dataclasses.replace(CFG.vehicle, mass_kg=1.3))
    other = InspectionLoop.build(heavier, settings_)
    other.resume_from(ResumeState(None, None, None, False, None, None, learned))
    texts = [e.text for e in other.machine.events if isinstance(e, Say)]
    assert any(t.startswith("ESTIMATE: the saved estimate is discarded: learned under another "
                            "configuration (vehicle.mass_kg") for t in texts), texts
