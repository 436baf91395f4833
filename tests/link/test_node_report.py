"""The companion's once-a-second report goes out a few messages a loop round.

Finding (gaps.py --stalls 2, 400 Hz, one idle minute): the report, about 25
NAMED_VALUE_FLOATs on each of two links, the stats row, the log and the state file in one
round, took 2.5-2.9 ms of wall time (1.5 ms of CPU) every second, the longest span of the
loop: a sample arriving meanwhile waited for it, and one more late wake-up made two samples
queue and one go unanswered. Real sockets: the node against the fake autopilot."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from bimppi_link.link.node import STATS_VALUES_PER_ROUND
from bimppi_link.protocol import CompanionValue

from .fakes import Gcs, wait_for
from .test_node import Harness


def test_the_seconds_report_goes_out_a_few_values_a_round(tmp_path: Path) -> None:
    h = Harness(tmp_path)
    gcs = Gcs(h.gcs_port)
    lock = threading.Lock()
    sent = [0]
    per_round: list[int] = []
    try:
        gcs.conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # the node then reports to it too
        for link in h.node.links:
            send = link.mav.named_value_float_send

            def counted(*args: Any, _send: Any = send) -> None:
                with lock:
                    sent[0] += 1
                _send(*args)

            link.mav.named_value_float_send = counted
        periodic = h.node._periodic

        def round_counted(now: float) -> None:
            with lock:
                before = sent[0]
            periodic(now)
            with lock:
                per_round.append(sent[0] - before)

        h.node._periodic = round_counted  # type: ignore[method-assign]
        # three reports on both links (about 25 values each)
        wait_for(lambda: sum(per_round) >= 3 * 2 * 20, timeout=10.0)
        got: set[str] = set()
        wait_for(lambda: _names(gcs, got) >= {CompanionValue.RATE, CompanionValue.TEXTS_SUPPRESSED},
                 timeout=10.0)  # the first value of a report and its last: all of it came
        with lock:
            rounds = list(per_round)
        assert max(rounds) <= STATS_VALUES_PER_ROUND, sorted(rounds)[-5:]
    finally:
        gcs.close()
        h.close()


def _names(gcs: Gcs, got: set[str]) -> set[str]:
    while (m := gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=False)) is not None:
        got.add(m.name)
    return got
