"""Texts said while the GCS link reached nobody reach the ground station once it is heard.

Finding (a fault run of the suite, tests/e2e/test_job_on_sitl.py): a companion restarted
mid-job said "resumed in INSPECT: job from ..." within a second of starting, before the
ground station (a udpin GCS link learns its peer from the first message; ground stations
beacon at 1 Hz) had been heard, and the text went nowhere. Real sockets; the companion
in a thread.
"""

from __future__ import annotations

import time
from pathlib import Path

from .fakes import Gcs, wait_for
from .test_node import Harness

LOST = "link lost"


def _texts_for(gcs: Gcs, seconds: float) -> list[str]:
    """Every STATUSTEXT (first chunks) the ground station receives within `seconds`,
    beaconing as a ground station does."""
    got: list[str] = []
    end = time.monotonic() + seconds
    next_beacon = 0.0
    while time.monotonic() < end:
        if time.monotonic() >= next_beacon:
            gcs.heartbeat()
            next_beacon = time.monotonic() + 0.5
        m = gcs.conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.05)
        if m is not None and m.chunk_seq == 0:
            got.append(m.text)
    return got


def test_a_text_said_before_the_ground_station_is_heard_reaches_it_once(
        tmp_path: Path) -> None:
    h = Harness(tmp_path, heartbeat_timeout_s=0.5)
    gcs = None
    try:
        wait_for(lambda: h.node.watch.up)
        h.ap.stop()  # the autopilot goes silent: the companion says the link is lost
        wait_for(lambda: not h.node.watch.up)
        assert h.node.gcs is not None and not h.node.gcs.reaches_a_peer, \
            "the GCS link must not have heard a ground station yet"
        gcs = Gcs(h.gcs_port)
        texts = _texts_for(gcs, 3.0)
        lost = [t for t in texts if LOST in t]
        assert len(lost) == 1, texts
        assert lost[0].startswith("autopilot silent for "), lost
    finally:
        if gcs is not None:
            gcs.close()
        h.close()
