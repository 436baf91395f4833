"""`bimppi sim`: the paper's regulation and tracking, their JSON, and the tuned config."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bimppi_link.cli import main

ROOT = Path(__file__).resolve().parents[2]
TUNED = str(ROOT / "configs" / "tuned.yaml")
REG_KEYS = {"steady_state_error_rad", "overshoot_pct", "settling_time_s",
            "max_abs_torque_nm", "torque_energy"}
TRACK_KEYS = {"max_abs_error_deg", "mean_error_deg", "rms_error_deg", "max_abs_torque_nm",
              "torque_energy", "saturated_fraction"}


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def regulate_report() -> dict:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["sim", "regulate", "--json"]) == 0
    return json.loads(buf.getvalue())


def test_regulate_json_shape(regulate_report: dict) -> None:
    r = regulate_report
    assert r["scenario"] == "regulate" and r["dt"] == 0.001 and r["seed"] == 0
    assert set(r["controllers"]) == {"sdre", "integral_sdre", "servo_sdre"}
    for m in r["controllers"].values():
        assert set(m) == REG_KEYS


def test_integrators_remove_the_steady_state_error(regulate_report: dict) -> None:
    # Fig. 5: the plain SDRE cannot reject the disturbance's shift; both integrators can.
    c = regulate_report["controllers"]
    assert c["sdre"]["steady_state_error_rad"] > 0.005
    assert c["sdre"]["settling_time_s"] is None
    for name in ("integral_sdre", "servo_sdre"):
        assert c[name]["steady_state_error_rad"] < 0.25 * c["sdre"]["steady_state_error_rad"]
        assert c[name]["settling_time_s"] is not None
        assert c[name]["overshoot_pct"] > 0.0  # integrators overshoot (Fig. 5a)
    # Not asserted: the paper's "more energy with an integrator". Here the initial impulse,
    # shared by all three, dominates the torque energy (README, results).


def test_servo_and_integral_sdre_behave_alike(regulate_report: dict) -> None:
    c = regulate_report["controllers"]
    a, b = c["integral_sdre"], c["servo_sdre"]
    assert a["settling_time_s"] == pytest.approx(b["settling_time_s"], rel=0.25)
    assert a["max_abs_torque_nm"] == pytest.approx(b["max_abs_torque_nm"], rel=0.25)


def test_same_seed_same_numbers_other_seed_other_numbers(capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    args = ["sim", "track", "--json", "--controllers", "integral_sdre", "--duration", "5"]
    a = run_json(capsys, *args)
    b = run_json(capsys, *args)
    c = run_json(capsys, *args, "--seed", "7")
    assert a == b
    assert a["controllers"] != c["controllers"]


@pytest.fixture(scope="module")
def tuned_track() -> dict:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["sim", "track", "--json", "--config", TUNED,
                     "--controllers", "integral_sdre,pid"]) == 0
    return json.loads(buf.getvalue())


def test_track_json_shape(capsys: pytest.CaptureFixture[str]) -> None:
    r = run_json(capsys, "sim", "track", "--json", "--duration", "2")
    assert r["scenario"] == "track"
    assert set(r["controllers"]) == {"sdre", "integral_sdre", "servo_sdre", "pid"}
    for m in r["controllers"].values():
        assert set(m) == TRACK_KEYS


def test_tuned_integral_sdre_meets_its_goal(tuned_track: dict) -> None:
    c = tuned_track["controllers"]
    isdre = c["integral_sdre"]
    assert isdre["max_abs_error_deg"] <= 1.0
    assert isdre["saturated_fraction"] == 0.0  # torque within the motors' limits
    assert isdre["max_abs_error_deg"] < c["pid"]["max_abs_error_deg"]


def test_plot_is_written(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib", reason="plots need the 'plot' extra")
    out = tmp_path / "fig.png"
    assert main(["sim", "track", "--duration", "3", "--controllers", "pid",
                 "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv", [
    ["sim", "regulate", "--dt", "-1"],
    ["sim", "regulate", "--dt", "nan"],
    ["sim", "track", "--rate-deg-s", "0"],
])
def test_bad_numbers_are_refused_by_the_parser(argv: list[str],
                                               capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "must be" in capsys.readouterr().err


def test_unknown_controller_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "track", "--controllers", "sdre,lqr"]) == 2
    assert "lqr" in capsys.readouterr().err


def test_broken_config_exits_2_naming_the_key(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("extends: paper\nvehicle:\n  mass_kg: -2\n")
    assert main(["sim", "regulate", "--config", str(f)]) == 2
    assert "vehicle.mass_kg" in capsys.readouterr().err
