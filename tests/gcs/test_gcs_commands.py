"""Pure command encoding, argument checks and ACK interpretation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bimppi_link.gcs.commands import (
    ArgumentError,
    ExitCode,
    Text,
    abort_command,
    command_from_words,
    estimate_command,
    goto_command,
    home_command,
    interpret_ack,
    mode_command,
    parse_direction,
    parse_plan_kind,
    parse_rate,
    parse_regime,
    pick_reason,
    plan_command,
)
from bimppi_link.protocol import (
    AUTOPILOT_COMPID,
    COMPANION_COMPID,
    INSPECTION_PLANS,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_ESTIMATE_RESET,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_GOTO,
    MAV_CMD_PLAN_START,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    PLAN_NAMES,
    PlanKind,
    Regime,
)


@pytest.mark.parametrize(("text", "regime"), [("N", Regime.N), ("r", Regime.R), (" I ", Regime.I),
                                              ("inspect", Regime.I), ("normal", Regime.N)])
def test_mode_encodes_contract_param2(text: str, regime: Regime) -> None:
    cmd = mode_command(parse_regime(text))
    assert cmd.command == MAV_CMD_DO_SET_MODE
    assert cmd.params[0] == 1  # custom mode enabled
    assert cmd.params[1] == int(regime)
    assert len(cmd.params) == 7


@pytest.mark.parametrize("bad", ["", "X", "2", "NR", "stabilize"])
def test_mode_refuses_unknown(bad: str) -> None:
    with pytest.raises(ArgumentError, match="N, R or I"):
        parse_regime(bad)


def test_plan_kinds_are_the_contract_names() -> None:
    for kind in INSPECTION_PLANS:
        assert parse_plan_kind(PLAN_NAMES[kind]) is kind
    assert parse_plan_kind("TOP_BOTTOM") is PlanKind.TOP_TO_BOTTOM
    with pytest.raises(ArgumentError, match="full, top-bottom, bottom-top"):
        parse_plan_kind("sideways")
    with pytest.raises(ArgumentError):
        parse_plan_kind("goto")  # its own command, not a MAV_CMD_PLAN_START kind


def test_goto_and_home_encoding() -> None:
    cmd = goto_command(90.0, 6.0, "-1")
    assert cmd.command == MAV_CMD_PLAN_GOTO and cmd.params[:3] == (90.0, 6.0, -1.0)
    assert goto_command("-45", 3, "shortest").params[:3] == (-45.0, 3.0, 0.0)
    assert home_command("Bottom", 6.0).params[:3] == (180.0, 6.0, 0.0)
    assert home_command("top", 6.0).params[:3] == (0.0, 6.0, 0.0)
    assert command_from_words(["home", "top", "--rate", "4"]).params[:3] == (0.0, 4.0, 0.0)
    assert command_from_words(["goto", "120", "--rate=5", "--direction", "+1"]).params[:3] \
        == (120.0, 5.0, 1.0)


@pytest.mark.parametrize(("words", "match"), [
    (["goto", "400", "--rate", "6"], "angle"),
    (["goto", "nan", "--rate", "6"], "angle"),
    (["goto", "90"], "--rate is required"),
    (["goto", "90", "--rate", "6", "--direction", "2"], "direction"),
    (["home", "side", "--rate", "6"], "top or bottom"),
    (["home", "top", "--rate", "6", "--direction", "1"], "unknown option"),
])
def test_goto_and_home_refusals(words: list[str], match: str) -> None:
    with pytest.raises(ArgumentError, match=match):
        command_from_words(words)


def test_plan_encoding() -> None:
    cmd = plan_command(PlanKind.BOTTOM_TO_TOP, 6.0, -1)
    assert cmd.command == MAV_CMD_PLAN_START
    assert cmd.params[:3] == (2.0, 6.0, -1.0)
    assert "bottom-top" in cmd.label


@pytest.mark.parametrize("bad", ["0", "-3", "nan", "inf", "fast", ""])
def test_rate_must_be_positive_finite(bad: str) -> None:
    with pytest.raises(ArgumentError, match="--rate"):
        parse_rate(bad)


def test_rate_maximum() -> None:
    assert parse_rate("20", 20.0) == 20.0
    with pytest.raises(ArgumentError, match="exceeds the maximum 20"):
        parse_rate("20.5", 20.0)


@given(st.floats(min_value=1e-6, max_value=1e6))
def test_any_positive_rate_is_accepted_exactly(rate: float) -> None:
    assert plan_command(PlanKind.FULL_PERIMETER, rate, 1).params[1] == rate


@pytest.mark.parametrize(("text", "value"), [("+1", 1), ("1", 1), ("-1", -1), (-1, -1)])
def test_direction(text: str, value: int) -> None:
    assert parse_direction(text) == value


@pytest.mark.parametrize("bad", ["0", "2", "+2", "left", "-0.5"])
def test_direction_refused(bad: str) -> None:
    with pytest.raises(ArgumentError, match="--direction"):
        parse_direction(bad)


def test_abort() -> None:
    assert abort_command().command == MAV_CMD_PLAN_ABORT
    assert abort_command().params == (0.0,) * 7


def test_words() -> None:
    assert command_from_words(["mode", "I"]) == mode_command(Regime.I)
    assert command_from_words(["abort"]) == abort_command()
    assert command_from_words(["inspect", "full", "--rate", "6"]) == plan_command(
        PlanKind.FULL_PERIMETER, 6.0, 1)
    assert command_from_words(["inspect", "top-bottom", "--rate=4", "--direction", "-1"]) == \
        plan_command(PlanKind.TOP_TO_BOTTOM, 4.0, -1)
    reset = command_from_words(["estimate", "reset"])
    assert reset == estimate_command("reset")
    assert (reset.command, reset.target_compid, reset.params) == (
        MAV_CMD_ESTIMATE_RESET, COMPANION_COMPID, (0.0,) * 7)


@pytest.mark.parametrize(("words", "match"), [
    ([], "expected mode"), (["mode"], "usage: mode"), (["abort", "now"], "no arguments"),
    (["inspect", "full"], "--rate is required"), (["inspect", "full", "--rate"], "missing"),
    (["inspect", "full", "--rate", "0"], "> 0"), (["inspect", "full", "--speed", "3"],
                                                  "unknown option"),
    (["fly"], "unknown command"), (["estimate"], "usage: estimate reset"),
    (["estimate", "forget"], "estimate: expected reset"),
])
def test_words_refused(words: list[str], match: str) -> None:
    with pytest.raises(ArgumentError, match=match):
        command_from_words(words)


@given(st.lists(st.text(max_size=12), max_size=6))
def test_words_never_crash(words: list[str]) -> None:
    try:
        cmd = command_from_words(words)
    except ArgumentError:
        return
    assert all(math.isfinite(p) for p in cmd.params)


def test_reason_is_the_companions_warning() -> None:
    texts = [Text(0.0, COMPANION_COMPID, MAV_SEVERITY_INFO, "mode I requested"),
             Text(0.1, COMPANION_COMPID, MAV_SEVERITY_WARNING, "I refused: not on the pipe"),
             Text(0.2, AUTOPILOT_COMPID, MAV_SEVERITY_WARNING, "autopilot noise"),
             Text(0.3, COMPANION_COMPID, MAV_SEVERITY_INFO, "later info")]
    assert pick_reason(texts, COMPANION_COMPID) == "I refused: not on the pipe"
    assert pick_reason(texts[:1], COMPANION_COMPID) is None  # info is progress, not a reason
    assert pick_reason(texts[2:3], COMPANION_COMPID) is None  # the autopilot's texts


@pytest.mark.parametrize(("result", "code", "word"), [
    (MAV_RESULT_ACCEPTED, ExitCode.ACCEPTED, "ACCEPTED"),
    (MAV_RESULT_DENIED, ExitCode.DENIED, "DENIED"),
    (MAV_RESULT_TEMPORARILY_REJECTED, ExitCode.BUSY, "TEMPORARILY_REJECTED"),
    (MAV_RESULT_UNSUPPORTED, ExitCode.FAILED, "UNSUPPORTED"),
    (MAV_RESULT_FAILED, ExitCode.FAILED, "FAILED"),
    (None, ExitCode.TIMEOUT, "timeout"),
])
def test_verdicts(result: int | None, code: ExitCode, word: str) -> None:
    v = interpret_ack(mode_command(Regime.I), result, "not on the pipe" if result else None)
    assert v.exit_code == code
    assert word in v.summary
    if result not in (None, MAV_RESULT_ACCEPTED):
        assert "not on the pipe" in v.summary


def test_exit_codes_are_distinct() -> None:
    assert len({int(c) for c in ExitCode}) == len(ExitCode)


def test_tracker_waits_for_the_warning_after_the_ack() -> None:
    from bimppi_link.gcs.tracker import AckTracker

    from .mav import message

    cmd = plan_command(PlanKind.FULL_PERIMETER, 6.0, 1)
    t = AckTracker(cmd, target_sysid=1, gcs_sysid=255, sent_at=0.0, timeout=3.0, grace=0.5)
    t.feed(message(1, COMPANION_COMPID, "statustext", MAV_SEVERITY_INFO, b"entering I"), 0.1)
    t.feed(message(2, COMPANION_COMPID, "command_ack", MAV_CMD_PLAN_START, 0), 0.15)  # other S
    t.feed(message(1, COMPANION_COMPID, "command_ack", MAV_CMD_DO_SET_MODE, 0), 0.15)  # other
    t.feed(message(1, COMPANION_COMPID, "command_ack", MAV_CMD_PLAN_START,
                   MAV_RESULT_TEMPORARILY_REJECTED, 0, 0, 255, 190), 0.2)
    assert t.poll(0.3) is None  # refusal known, reason not yet
    t.feed(message(1, COMPANION_COMPID, "statustext", MAV_SEVERITY_WARNING, b"busy: ramp"), 0.4)
    v = t.poll(0.4)
    assert v is not None and v.exit_code == ExitCode.BUSY and v.reason == "busy: ramp"


def test_tracker_ignores_acks_for_another_gcs_and_times_out() -> None:
    from bimppi_link.gcs.tracker import AckTracker

    from .mav import message

    t = AckTracker(abort_command(), 1, 255, 0.0, timeout=1.0)
    t.feed(message(1, COMPANION_COMPID, "command_ack", MAV_CMD_PLAN_ABORT, 0, 0, 0, 200, 190),
           0.1)
    assert t.poll(0.9) is None
    v = t.poll(1.0)
    assert v is not None and v.exit_code == ExitCode.TIMEOUT
