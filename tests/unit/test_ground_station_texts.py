"""The scripted ground station's text window (harness.GroundStation.texts): what arrived
from whom between two wall times, ends included."""

from __future__ import annotations

from bimppi_link.harness import AUTOPILOT, NODE, GroundStation
from bimppi_link.processes import free_udp_port


def test_texts_within_a_window_from_one_sender() -> None:
    gs = GroundStation(free_udp_port(), None)
    try:
        with gs._lock:  # what the reader thread would have recorded
            gs.seen.texts = [(1.0, AUTOPILOT, "a"), (2.0, AUTOPILOT, "b"), (2.5, NODE, "c"),
                             (3.0, AUTOPILOT, "d")]
        assert gs.texts(AUTOPILOT) == ["a", "b", "d"]
        assert gs.texts(AUTOPILOT, 2.0) == ["b", "d"]
        assert gs.texts(AUTOPILOT, 1.5, 2.9) == ["b"]
        assert gs.texts(None, 2.0, 3.0) == ["b", "c", "d"]
        assert gs.texts(NODE, 0.0, 2.4) == []
    finally:
        gs.close()
