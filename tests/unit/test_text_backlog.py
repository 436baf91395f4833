"""texts.Backlog: what a link that reached nobody is told once somebody listens."""

from __future__ import annotations

import doctest

from hypothesis import given
from hypothesis import strategies as st

from bimppi_link import texts
from bimppi_link.texts import BACKLOG_AGE_S, BACKLOG_TEXTS, Backlog

said = st.lists(st.tuples(st.floats(0.0, 200.0), st.integers(0, 7), st.text(max_size=20)),
                max_size=3 * BACKLOG_TEXTS)


@given(said, st.floats(0.0, 400.0))
def test_the_newest_fresh_texts_in_order_and_the_rest_counted(
        texts_said: list[tuple[float, int, str]], now: float) -> None:
    texts_said.sort(key=lambda t: t[0])  # said in time order
    b = Backlog()
    for at, severity, text in texts_said:
        b.keep(severity, text, at)
    missed, left_out = b.take(now)
    kept = texts_said[-BACKLOG_TEXTS:] if texts_said else []
    assert missed == [(sev, text) for at, sev, text in kept if now - at <= BACKLOG_AGE_S]
    assert len(missed) + left_out == len(texts_said)
    assert len(b) == 0 and b.take(now) == ([], 0)


def test_the_module_examples() -> None:
    failed, tried = doctest.testmod(texts)
    assert tried > 0 and failed == 0
