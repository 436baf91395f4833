"""The demo's parts that need no process: its scenarios (data the SITL's pilot reads), the
command lines it starts its children with, and the commands its ground station sends."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from bimppi_link.demo import PLAN_KINDS
from bimppi_link.demo_scenario import HOLD_COLLECTIVE_PWM, scenario, scenario_yaml
from bimppi_link.events import Guard, deny, guard_of_refusal, refusal_text
from bimppi_link.harness import PASSING_GUARDS, arm_command, raw_command
from bimppi_link.processes import node_args, sitl_args
from bimppi_link.protocol import MAV_CMD_COMPONENT_ARM_DISARM, CopterMode
from sitl.pilot import load


@pytest.mark.parametrize("plan", list(PLAN_KINDS))
def test_each_plan_has_a_scenario_the_pilot_accepts(plan: str, tmp_path: Path) -> None:
    path = tmp_path / "scenario.yaml"
    path.write_text(scenario_yaml(plan), encoding="utf-8")
    assert yaml.safe_load(path.read_text()) == scenario(plan)
    loaded = load(path)
    assert loaded.name == f"demo-{plan}"


@pytest.mark.parametrize("plan", ["full", "top-bottom"])
def test_on_the_pipe_the_collective_goes_up_when_the_companion_has_inspect(plan: str) -> None:
    first = scenario(plan)["steps"][0]
    assert first["when_mode"] == CopterMode.INSPECT.name
    assert first["rc"] == {"throttle": HOLD_COLLECTIVE_PWM}


def test_an_unknown_plan_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="'sideways'"):
        scenario("sideways")


def test_children_get_only_the_options_they_were_given() -> None:
    args = sitl_args(port=1, gcs_port=2, scenario=None, seed=3, speedup=2.0)
    assert args == ["-m", "sitl", "--companion", "udpin:127.0.0.1:1", "--gcs",
                    "udpin:127.0.0.1:2", "--seed", "3", "--speedup", "2"]
    args = sitl_args(port=1, gcs_port=2, scenario=Path("/s.yaml"), seed=3, speedup=2.5,
                     truth_log=Path("/t.csv"), lockstep_s=1.0)
    assert args[-6:] == ["--lockstep", "1", "--scenario", "/s.yaml", "--truth-log", "/t.csv"]
    args = node_args(autopilot_url="udpout:127.0.0.1:9", gcs_port=4, log_dir=Path("/l"),
                     vehicle_config="", controller="pid", extra=["--verbose"])
    assert args == ["-m", "bimppi_link", "link", "--autopilot", "udpout:127.0.0.1:9",
                    "--gcs", "udpin:127.0.0.1:4", "--log-dir", "/l", "--controller", "pid",
                    "--verbose"]


def test_raw_commands_pad_their_params() -> None:
    cmd = raw_command(31010, 0, 6, 1)
    assert cmd.command == 31010 and cmd.params == (0.0, 6.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    assert arm_command().command == MAV_CMD_COMPONENT_ARM_DISARM
    assert arm_command().params[0] == 1.0 and arm_command(False).params[0] == 0.0


def test_the_ground_station_asks_again_while_the_autopilot_echo_is_awaited() -> None:
    # Found in a lossy-link run: I asked for before the first echo through the lossy link
    # was refused ("no ACTUATOR_CONTROL_TARGET echo ... yet") and the test gave up, though
    # the echo comes; another contract version does not, and is not asked again.
    unknown = deny(Guard.ECHO, "no ACTUATOR_CONTROL_TARGET echo from the autopilot yet")
    other = deny(Guard.CONTRACT, "autopilot implements contract v2, this companion needs v3")
    assert guard_of_refusal(refusal_text("SET_MODE", unknown)) in PASSING_GUARDS
    assert guard_of_refusal(refusal_text("SET_MODE", other)) not in PASSING_GUARDS
