"""The tuning procedure's pieces: robustness check and a short, reproducible search."""

from __future__ import annotations

import pytest
import yaml

from bimppi_link import config
from bimppi_link.schema import deep_merge
from bimppi_link.sim import tune

CFG = config.load()


def test_too_little_stiffness_at_the_top_is_unstable() -> None:
    # A PID with kp below m g r cannot hold the vehicle on top of the pipe.
    weak = tune.with_params(CFG, "pid", (0.5 * 1.0454 * 9.81 * 0.12, 0.3, 0.1), False)
    stable, _ = tune.loop_margins(weak, "pid")
    assert not stable


def test_gravity_feedforward_removes_the_need_for_stiffness() -> None:
    weak = tune.with_params(CFG, "pid", (0.5 * 1.0454 * 9.81 * 0.12, 0.3, 0.1), True)
    stable, margin = tune.loop_margins(weak, "pid")
    assert stable and margin > 0


def test_more_lag_means_less_phase_margin() -> None:
    cfg = tune.with_params(CFG, "integral_sdre", (1.0, 1.5, 1.0), False)
    _, fast = tune.loop_margins(cfg, "integral_sdre", motor_lag_s=0.005)
    _, slow = tune.loop_margins(cfg, "integral_sdre", motor_lag_s=0.05)
    assert slow < fast


def test_short_search_is_reproducible_and_yields_loadable_yaml() -> None:
    a = tune.tune(CFG, "pid", False, max_evaluations=2)
    b = tune.tune(CFG, "pid", False, max_evaluations=2)
    assert a["params"] == b["params"]
    merged = deep_merge(yaml.safe_load(config.shipped_text("paper")), yaml.safe_load(a["yaml"]))
    assert config.from_mapping(merged).controller.pid.kp == pytest.approx(a["params"][0],
                                                                         rel=1e-3)
