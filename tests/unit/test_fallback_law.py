"""The adaptive controller's fallback law: what it flies while the gravity is not trusted
(adaptive.fallback_*, by default the configured law), in one place (adaptation.fallback_law)
for the controller and for `bimppi sim robust --fallback`."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link import cli, config
from bimppi_link.adaptation import fallback_law, make_adaptive
from bimppi_link.control import IntegralSdreController
from bimppi_link.identify import RlsEstimator
from bimppi_link.plant import PipeRotation
from bimppi_link.sim.robust import margins_over

TUNED = config.load("tuned")
ADAPTIVE = config.load("adaptive")
PLANT = PipeRotation.from_vehicle(ADAPTIVE.vehicle)


def _with_fallback(cfg: config.Config, q11: float, q22: float, ki: float) -> config.Config:
    return dataclasses.replace(cfg, adaptive=dataclasses.replace(
        cfg.adaptive, fallback_q11=q11, fallback_q22=q22, fallback_integral_gain=ki))


def test_without_fallback_weights_the_fallback_is_the_configured_law() -> None:
    unset = dataclasses.replace(ADAPTIVE, adaptive=dataclasses.replace(
        ADAPTIVE.adaptive, fallback_q11=None, fallback_q22=None, fallback_r=None,
        fallback_integral_gain=None))
    assert fallback_law(unset).controller == dataclasses.replace(
        ADAPTIVE.controller, kind="integral_sdre", gravity_feedforward=False)
    assert fallback_law(TUNED).controller == TUNED.controller


@settings(max_examples=30, deadline=None)
@given(st.floats(-7.0, 7.0), st.floats(0.05, 2.0), st.floats(0.2, 3.0), st.floats(1.0, 30.0))
def test_untrusted_the_adaptive_controller_has_the_fallback_gains(phi, q11, q22, ki) -> None:
    cfg = _with_fallback(ADAPTIVE, q11, q22, ki)
    adaptive = make_adaptive(cfg)
    adaptive.set_model(RlsEstimator(
        adaptive.model, cfg.vehicle.weight_n).estimate())  # nothing trusted
    assert not adaptive.gravity_compensation
    w = cfg.controller.sdre
    fixed = IntegralSdreController(PLANT, q11, q22, w.r, ki)
    assert adaptive.gains(phi, 0.0) == fixed.gains(phi, 0.0)
    # The compensated law keeps its own weights.
    a = cfg.adaptive
    assert adaptive._weights[True] == (a.q11, a.q22, a.r, a.integral_gain)


def test_the_shipped_fallback_law_is_stable_over_the_whole_box() -> None:
    """The law flown before the load is known is the one checked against the uncertainty:
    the tuned law alone has 151 unstable points of 3888 (docs/tuning.md)."""
    assert margins_over(TUNED)["unstable"] > 0
    m = margins_over(fallback_law(ADAPTIVE))
    assert m["points"] == 3888 and m["unstable"] == 0
    assert m["phase_margin_deg"] > 10.0


def test_robust_fallback_checks_and_names_the_fallback_law(capsys: pytest.CaptureFixture
                                                           ) -> None:
    assert cli.main(["sim", "robust", "--config", "adaptive", "--fallback", "--no-sim"]) == 0
    out = capsys.readouterr().out
    fb = fallback_law(ADAPTIVE).controller
    assert "the adaptive controller's fallback law" in out
    assert f"q22 {fb.sdre.q22:g}" in out and f"K_I {fb.integral_gain:g}" in out
    unstable = margins_over(fallback_law(ADAPTIVE))["unstable"]
    assert f"({unstable} unstable)" in out
