"""The node over real loopback sockets with a configuration that adapts (issue 14): the
ground station gets the estimate's NAMED_VALUE_FLOATs; with one that does not, it gets
none of them."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from bimppi_link.protocol import EstimateValue

from .fakes import node_beside_fakes


def names_received(tmp: Path, vehicle: str, seconds: float) -> set[str]:
    seen: set[str] = set()
    with node_beside_fakes(tmp, vehicle) as (_, gcs):
        gcs.heartbeat()
        end = time.monotonic() + seconds
        while time.monotonic() < end and not set(EstimateValue) <= seen:
            m = gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.1)
            if m is not None:
                seen.add(m.name)
    return seen


@pytest.mark.parametrize(("vehicle", "sent"), [("adaptive", True), ("tuned", False)])
def test_the_estimate_is_sent_only_while_the_configuration_adapts(
        tmp_path: Path, vehicle: str, sent: bool) -> None:
    seen = names_received(tmp_path, vehicle, 4.0 if sent else 2.5)
    assert bool(seen & set(EstimateValue)) is sent
    if sent:
        assert set(EstimateValue) <= seen
    else:
        assert seen  # the other statistics came: the absence means something
