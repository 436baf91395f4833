from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bimppi_link.plans import BOTTOM, TOP, PlanRefusedError, Reference, make_plan
from bimppi_link.protocol import PlanKind

TOL = math.radians(15)


def test_full_perimeter_from_top_ends_one_turn_on() -> None:
    p = make_plan(0, 6.0, 1, 0.02, 20.0, TOL)
    assert p.kind is PlanKind.FULL_PERIMETER
    assert p.end == pytest.approx(2 * math.pi)
    assert p.rate == pytest.approx(math.radians(6))
    assert make_plan(0, 6.0, -1, 2 * math.pi + 0.01, 20.0, TOL).end == pytest.approx(0.0)


def test_half_plans_end_on_the_other_side() -> None:
    assert make_plan(1, 6, 1, 0.0, 20, TOL).end == pytest.approx(math.pi)
    assert make_plan(1, 6, -1, 0.0, 20, TOL).end == pytest.approx(-math.pi)
    assert make_plan(2, 6, 1, math.pi, 20, TOL).end == pytest.approx(2 * math.pi)
    assert make_plan(2, 6, 1, -math.pi, 20, TOL).end == pytest.approx(0.0)
    assert make_plan(2, 6, 1, math.pi, 20, TOL).end_position == TOP
    assert make_plan(1, 6, 1, 0.0, 20, TOL).end_position == BOTTOM


@pytest.mark.parametrize(("args", "guard"), [
    ((7, 6, 1, 0.0), "kind"), ((0.5, 6, 1, 0.0), "kind"), ((math.nan, 6, 1, 0.0), "kind"),
    ((0, 0, 1, 0.0), "rate"), ((0, -3, 1, 0.0), "rate"), ((0, 25, 1, 0.0), "rate"),
    ((0, math.inf, 1, 0.0), "rate"), ((0, math.nan, 1, 0.0), "rate"),
    ((0, 6, 0, 0.0), "direction"), ((0, 6, 2, 0.0), "direction"),
    ((0, 6, math.nan, 0.0), "direction"),
    ((0, 6, 1, math.radians(90)), "start"), ((1, 6, 1, math.pi), "start"),
    ((2, 6, 1, 0.0), "start"), ((0, 6, 1, math.nan), "fresh"),
])
def test_refusals_name_their_guard(args: tuple[float, ...], guard: str) -> None:
    with pytest.raises(PlanRefusedError) as exc:
        make_plan(args[0], args[1], args[2], args[3], 20.0, TOL)
    assert exc.value.guard == guard
    assert exc.value.reason


def test_reference_ramps_then_holds() -> None:
    r = Reference(0.1, 1.1, 0.5, 2.0)
    assert r.at(2.0) == (pytest.approx(0.1), pytest.approx(0.5))
    assert r.at(3.0)[0] == pytest.approx(0.6)
    assert r.at(10.0) == (1.1, 0.0)
    assert r.done(10.0) and not r.done(3.0)
    r.restart(0.9, 20.0)  # re-anchored where the vehicle is: no jump
    assert r.at(20.0)[0] == pytest.approx(0.9)
    assert r.at(20.2)[0] == pytest.approx(1.0)
    back = Reference(2.0, 1.0, 0.5, 0.0)  # behind the end: ramps back, never jumps
    assert back.at(1.0) == (pytest.approx(1.5), pytest.approx(-0.5))
    h = Reference.hold(0.3)
    assert h.at(5.0) == (0.3, 0.0) and h.done(0.0)


@given(start=st.floats(-20, 20), end=st.floats(-20, 20), rate=st.floats(0.01, 2),
       t=st.floats(0, 100))
def test_reference_is_between_start_and_end_and_continuous(start: float, end: float,
                                                            rate: float, t: float) -> None:
    r = Reference(start, end, rate, 0.0)
    ref, _ = r.at(t)
    assert min(start, end) - 1e-9 <= ref <= max(start, end) + 1e-9
    ref2, _ = r.at(t + 0.01)
    assert abs(ref2 - ref) <= rate * 0.01 + 1e-9
