"""The MAVProxy module with several masters (`--master` twice): the autopilot on one link,
the companion on another. Commands must go on the link the companion is heard on."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

from bimppi_link.link.endpoint import Endpoint
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    AUTOPILOT_COMPID,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_CMD_DO_SET_MODE,
    MAV_TYPE_QUADROTOR,
)

from .mavproxy_run import require_mavproxy, run_mavproxy
from .responder import FakeCompanion

pytestmark = pytest.mark.mavproxy


class FakeAutopilot:
    """An autopilot's GCS port: HEARTBEATs from (1, 1) to whoever spoke; records the rest."""

    def __init__(self) -> None:
        self.port = free_udp_port()
        self.link = Endpoint(f"udpin:127.0.0.1:{self.port}", sysid=1, compid=AUTOPILOT_COMPID,
                             name="fake autopilot")
        self.received: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 0.2
                self.link.mav.heartbeat_send(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             1, 0, 3)
            self.link.wait(0.05)
            self.received += [m for m in self.link.recv_batch()
                              if m.get_type() == "COMMAND_LONG"]

    def __enter__(self) -> FakeAutopilot:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join(5)
        self.link.close()


@pytest.mark.parametrize("companion_first", [False, True])
def test_commands_reach_the_companion_on_whichever_master_it_is(
        tmp_path: Path, companion_first: bool) -> None:
    require_mavproxy()
    with FakeAutopilot() as ap, FakeCompanion() as companion:
        masters = [companion.url, ap.url] if companion_first else [ap.url, companion.url]
        out = run_mavproxy(masters[0], ["bimppi mode R"],
                           [r"bimppi: mode R: (?!waiting)"], tmp_path,
                           extra_args=[f"--master={masters[1]}"])
        to_companion = list(companion.received)
        to_autopilot = list(ap.received)
    assert "bimppi: mode R: ACCEPTED" in out, out
    assert [m.command for m in to_companion] == [MAV_CMD_DO_SET_MODE]  # once, on one link
    assert not [m for m in to_autopilot if m.target_component != AUTOPILOT_COMPID]
