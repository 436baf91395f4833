"""Every shipped scenario flies headless to its declared outcome; bad files name the key."""

from __future__ import annotations

import pytest

from bimppi_link.schema import ConfigError
from sitl import config as sim_config
from sitl import headless, pilot


def test_the_required_scenarios_are_shipped() -> None:
    assert {"pipe-top", "floor-to-pipe", "pipe-to-floor", "top-bottom-end",
            "bottom-top-start"} <= set(pilot.shipped())


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("name", pilot.shipped())
def test_scenario_reaches_its_outcome(name: str, seed: int) -> None:
    scenario = pilot.load(name)
    v, _ = headless.run_scenario(scenario, seed=seed)
    outcome = headless.check(scenario, v)
    assert outcome.ok, outcome.problems


def test_scenario_errors_name_the_key(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsteps:\n  - {at: 1}\n  - {at: 2, rc: {throttle: 5000}}\n")
    with pytest.raises(ConfigError) as exc:
        pilot.load(bad)
    assert exc.value.key == "steps[1].rc.throttle"
    bad.write_text("name: x\nsteps:\n  - {at: 2}\n  - {at: 1}\n")
    with pytest.raises(ConfigError, match=r"steps\[1\]\.at"):
        pilot.load(bad)
    bad.write_text("name: x\nstart: {where: roof}\n")
    with pytest.raises(ConfigError, match=r"start\.where"):
        pilot.load(bad)


def test_unknown_scenario_lists_the_shipped_ones() -> None:
    with pytest.raises(ConfigError, match="pipe-top"):
        pilot.load("no-such-scenario")


def test_sim_config_errors_name_the_key(tmp_path) -> None:
    with pytest.raises(ConfigError) as exc:
        sim_config.from_mapping({"motors": {"time_constant": 0.1}})
    assert exc.value.key == "motors.time_constant"
    with pytest.raises(ConfigError, match=r"pipe\.diameter_m"):
        sim_config.from_mapping({"pipe": {"diameter_m": 0.5}})
    with pytest.raises(ConfigError, match=r"physics\.rate_hz"):
        sim_config.from_mapping({"physics": {"rate_hz": 300}})
    with pytest.raises(ConfigError, match=r"autopilot\.loop_rate_hz"):
        sim_config.from_mapping({"autopilot": {"loop_rate_hz": 300}})
    f = tmp_path / "sim.yaml"
    f.write_text("motors: {time_constant_s: 0.05}\n")
    child = tmp_path / "child.yaml"
    child.write_text("extends: sim.yaml\npipe: {diameter_m: 0.2, com_to_axis_m: 0.16}\n")
    cfg = sim_config.from_mapping(sim_config.resolve_file(child))
    assert cfg.motors.time_constant_s == 0.05 and cfg.pipe.diameter_m == 0.2


def test_truth_log_is_written(tmp_path) -> None:
    scenario = pilot.load("pipe-to-floor")
    out = tmp_path / "truth.csv"
    headless.run_scenario(scenario, duration_s=3.0, truth_log=out)
    lines = out.read_text().splitlines()
    assert lines[0].startswith("t_s,contact,x_m")
    assert len(lines) == 1 + 300  # 100 Hz for 3 s
    assert "air" in out.read_text()
