"""`bimppi demo`'s verdict, on result dictionaries alone (no processes)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pytest

from bimppi_link import demo
from bimppi_link.demo import DEFAULT_ERROR_BOUND_DEG, FAILURE_REASONS, judge


def _result(**changes: Any) -> dict[str, Any]:
    r: dict[str, Any] = {"plan": "full", "controller": "integral_sdre", "completed": True,
                         "lost_contact": False, "max_abs_error_deg": 2.1,
                         "mean_error_deg": 0.1, "rms_error_deg": 0.8, "autopilot_holds": 0,
                         "frames_sent": 7000, "frames_rejected": 0, "output_dir": "/tmp/x"}
    r.update(changes)
    return r


def test_a_clean_run_passes_and_says_why() -> None:
    o = judge(_result())
    assert o.passed and o.failures == ()
    assert o.line.startswith("bimppi demo: PASSED") and "2.10 deg <= 3 deg" in o.line


def test_default_bound_is_three_degrees() -> None:
    assert DEFAULT_ERROR_BOUND_DEG == 3.0
    assert judge(_result(max_abs_error_deg=3.0)).passed
    assert judge(_result(max_abs_error_deg=3.01)).failures == ("error_bound",)


def test_the_finding_a_hold_let_the_vehicle_fall_but_the_plan_completed() -> None:
    o = judge(_result(lost_contact=True, autopilot_holds=1, max_abs_error_deg=40.0))
    assert not o.passed
    assert o.failures == ("contact_lost", "error_bound", "autopilot_held")
    assert o.line.startswith("bimppi demo: FAILED: contact_lost")
    assert "1 HOLD)" in o.line and "40.00 deg > 3 deg" in o.line


def test_a_hold_alone_fails_even_when_everything_else_is_fine() -> None:
    o = judge(_result(autopilot_holds=2))
    assert o.failures == ("autopilot_held",) and "2 HOLDs" in o.line


@pytest.mark.parametrize(("changes", "bound", "failures"), [
    ({"completed": False, "problem": "plan did not complete (timed out)",
      "max_abs_error_deg": None}, 3.0, ("not_completed", "error_bound")),
    ({"lost_contact": None}, 3.0, ("contact_unknown",)),
    ({"max_abs_error_deg": 4.0}, 5.0, ()),
    ({"max_abs_error_deg": 2.0}, 1.5, ("error_bound",)),
    ({"max_abs_error_deg": float("nan")}, 3.0, ("error_bound",)),
])
def test_each_reason(changes: dict[str, Any], bound: float, failures: tuple[str, ...]) -> None:
    o = judge(_result(**changes), bound)
    assert o.failures == failures
    assert o.passed is (not failures)
    for code in failures:
        assert code in FAILURE_REASONS and code in o.line


def test_a_problem_is_quoted_in_the_line() -> None:
    o = judge(_result(completed=False, problem="I refused: collective"))
    assert "not_completed (the operation did not complete: I refused: collective)" in o.line


def _cli_run(monkeypatch: pytest.MonkeyPatch, result: dict[str, Any], *argv: str) -> int:
    def fake_run_demo(opts: demo.DemoOptions) -> dict[str, Any]:
        r = dict(result)
        o = judge(r, opts.error_bound_deg)
        r.update({"outcome": "passed" if o.passed else "failed", "failures": list(o.failures),
                  "error_bound_deg": opts.error_bound_deg, "verdict": o.line})
        return r

    monkeypatch.setattr(demo, "run_demo", fake_run_demo)
    parser = argparse.ArgumentParser()
    demo.register(parser.add_subparsers())
    args = parser.parse_args(["demo", *argv])
    return int(args.func(args))


def test_cli_exit_code_json_and_final_line(monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert _cli_run(monkeypatch, _result(), "--json") == 0
    out, err = capsys.readouterr()
    got = json.loads(out)
    assert set(got) == set(demo.JSON_KEYS)
    assert got["outcome"] == "passed" and got["failures"] == [] and got["error_bound_deg"] == 3
    assert err.strip().startswith("bimppi demo: PASSED")

    assert _cli_run(monkeypatch, _result(lost_contact=True, autopilot_holds=1), "--json") == 1
    got = json.loads(capsys.readouterr().out)
    assert got["outcome"] == "failed" and got["failures"] == ["contact_lost", "autopilot_held"]

    assert _cli_run(monkeypatch, _result(max_abs_error_deg=4.0), "--error-bound", "5") == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("bimppi demo: PASSED")
    assert _cli_run(monkeypatch, _result(max_abs_error_deg=4.0)) == 1
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(
        "bimppi demo: FAILED: error_bound")


def test_cli_refuses_a_bound_that_is_not_positive(monkeypatch: pytest.MonkeyPatch) -> None:
    assert _cli_run(monkeypatch, _result(), "--error-bound", "0") == 2


def test_truth_summary_counts_hold_entries(tmp_path: Path) -> None:
    header = "t_s,contact,mode,insp_state,rej_target\n"
    rows = ["0.0,pipe,0,0,0", "0.1,pipe,51,1,0", "0.2,pipe,51,2,0", "0.3,pipe,51,2,0",
            "0.4,pipe,51,1,0", "0.5,air,51,2,0", "0.6,air,0,0,2"]
    path = tmp_path / "truth.csv"
    path.write_text(header + "\n".join(rows) + "\n", encoding="utf-8")
    t = demo.truth_summary(path)
    assert t == {"lost_contact": True, "frames_rejected": 2, "truth_holds": 2}


def test_the_command_line_paces_in_lock_step_unless_told_wall_clock() -> None:
    parser = argparse.ArgumentParser()
    demo.register(parser.add_subparsers())
    def wait(*argv: str) -> float | None:
        return demo.lockstep_wait(parser.parse_args(["demo", *argv]))

    assert wait() == demo.DEFAULT_LOCKSTEP_S
    assert wait("--lockstep") == demo.DEFAULT_LOCKSTEP_S
    assert wait("--lockstep", "3") == 3.0
    assert wait("--wall-clock") is None
    with pytest.raises(SystemExit):
        parser.parse_args(["demo", "--wall-clock", "--lockstep"])
