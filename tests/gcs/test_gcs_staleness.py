"""Staleness everywhere a value is shown (issue 12, item 7): every field carries its age,
and past its message type's limit a STALE marker, in `status`, `watch` (terminal and the
plot's title) and the one-line status; checked on the pure model and against a SITL
vehicle that is killed mid-watch."""

from __future__ import annotations

import io
import signal
import subprocess
import sys
import threading
import time
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bimppi_link.gcs.connection import GcsConnection
from bimppi_link.gcs.status import (
    STALE_AFTER_S,
    StatusModel,
    format_status,
    freshness,
    status_line,
)
from bimppi_link.gcs.watch import plot_title, terminal, watch_line
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import AUTOPILOT_COMPID

from .mavproxy_run import REPO
from .test_gcs_status import S, message


def heard(model: StatusModel, t_hb: float, t_att: float) -> None:
    model.feed(message(S, AUTOPILOT_COMPID, "heartbeat", 2, 3, 81, 0, 4), t_hb)
    model.feed(message(S, AUTOPILOT_COMPID, "attitude", 0, 0.1, 0.0, 0.0, 0, 0, 0), t_att)


@given(st.sampled_from(sorted(STALE_AFTER_S)), st.floats(0, 1e6), st.floats(0, 100))
def test_stale_exactly_past_the_limit_of_the_message_type(kind: str, t: float,
                                                           age: float) -> None:
    model = StatusModel()
    model._kind = kind
    model._stamp("roll", t)
    f = freshness(model.status, "roll", t + age)
    assert f is not None
    assert f.stale == (f.age_s > STALE_AFTER_S[kind])
    assert ("STALE" in f.tag()) == f.stale


def test_each_field_goes_stale_on_its_own() -> None:
    model = StatusModel()
    heard(model, 10.0, 0.0)  # heartbeats still come, ATTITUDE stopped 10 s ago
    lines = format_status(model, 10.5)
    hb = next(x for x in lines if x.startswith("autopilot "))
    roll = next(x for x in lines if x.startswith("roll"))
    assert "STALE" not in hb and "heartbeat 0.5 s" in hb
    assert "(STALE 10.5 s)" in roll
    assert "attitude 10.5 s" in status_line(model, 10.5)
    assert "autopilot" not in status_line(model, 10.5).split("STALE")[1]
    assert "(STALE 10.5 s)" in watch_line(model, 10.5)
    title, warn = plot_title(model, 10.5)
    assert warn and "STALE attitude 10.5 s" in title
    fresh = StatusModel()
    heard(fresh, 10.0, 10.0)
    fresh_screen = "\n".join(format_status(fresh, 10.5))
    assert "(STALE" not in fresh_screen and "heartbeat STALE" not in fresh_screen
    assert plot_title(fresh, 10.5)[1] is False
    assert "AP:ATTITUDE" not in "\n".join(format_status(model, 14.0))  # rate fell to 0


def test_killed_vehicle_is_shown_stale_in_watch_and_status() -> None:
    gcs, companion = free_udp_port(), free_udp_port()
    sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--companion",
                             f"udpin:127.0.0.1:{companion}", "--gcs", f"udpin:127.0.0.1:{gcs}",
                             "--quiet"], cwd=REPO)
    killed: list[float] = []

    def kill() -> None:
        killed.append(time.monotonic())
        sitl.send_signal(signal.SIGKILL)

    try:
        with GcsConnection(f"udpout:127.0.0.1:{gcs}") as conn:
            model = StatusModel()
            end = conn.clock() + 20.0
            while model.status.roll is None and conn.clock() < end:  # the vehicle is up
                msg = conn.recv(0.2)
                if msg is not None:
                    model.feed(msg, conn.clock())
            assert model.status.roll is not None
            out = io.StringIO()
            timer = threading.Timer(1.0, kill)
            start = conn.clock()
            timer.start()
            terminal(conn, None, out, duration=4.5, hz=10)
            rows = out.getvalue().splitlines()[1:]
            # rows are stamped with seconds since `start`; from past ATTITUDE's limit after
            # the kill on, every row marks the roll stale
            limit = STALE_AFTER_S["ATTITUDE"]
            late = [r for r in rows if float(r.split("s", 1)[0]) + start > killed[0] + limit]
            assert late, rows
            for row in late:
                assert "roll" in row and "(STALE" in row.split("roll", 1)[1].split("ref")[0], row
            assert "(STALE" in rows[-1].split("roll")[0], "the heartbeat too, 3.5 s on"
            early = [r for r in rows if float(r.split("s", 1)[0]) + start < killed[0]]
            assert any("STALE" not in r for r in early), rows
            # the status screen: its own model, fed until now, formatted now
            now = conn.clock()
            assert now - killed[0] > STALE_AFTER_S["HEARTBEAT"]
            screen = "\n".join(format_status(model, now))
            assert "heartbeat STALE" in screen and "(STALE" in screen
    finally:
        if sitl.poll() is None:
            sitl.kill()
        sitl.wait(10)


def test_the_documented_limits_are_the_codes() -> None:
    text = (REPO / "docs" / "gcs.md").read_text(encoding="utf-8")
    table = text.split("| message | what it carries here | stale after |", 1)[1]
    rows = [r.split("|") for r in table.split("\n\n", 1)[0].splitlines()[2:]]
    documented = {r[1].strip(): float(r[3].strip().removesuffix(" s")) for r in rows}
    assert documented == STALE_AFTER_S


def test_the_live_plot_title_turns_stale(monkeypatch: Any) -> None:
    """plot_live on a headless backend, fed one ATTITUDE and then nothing, on a clock the
    test advances: the title it is left with says STALE, in red."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bimppi_link.gcs import watch

    class Silent:
        """A connection that delivered one heartbeat and one ATTITUDE, then went quiet."""

        def __init__(self) -> None:
            self.t = 0.0
            self.queue = [message(S, AUTOPILOT_COMPID, "heartbeat", 2, 3, 81, 0, 4),
                          message(S, AUTOPILOT_COMPID, "attitude", 0, 0.1, 0, 0, 0, 0, 0)]

        def clock(self) -> float:
            return self.t

        def recv(self, timeout: float) -> Any:
            self.t += 0.05
            return self.queue.pop(0) if self.queue else None

    titles: list[tuple[str, Any]] = []
    real_close = plt.close

    def close(fig: Any) -> None:
        ax = fig.axes[0]
        titles.append((ax.get_title(), ax.title.get_color()))
        real_close(fig)

    monkeypatch.setattr(plt, "close", close)
    monkeypatch.setattr(plt, "pause", lambda _s: None)
    assert watch.plot_live(Silent(), None, 30.0, duration=4.0) == 0
    (title, color), = titles
    assert "STALE" in title and "attitude" in title, title
    assert color == "#d62728"
