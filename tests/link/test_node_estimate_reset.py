"""The learned estimate over real loopback sockets: kept across a restart of the companion
in its state file (however old the file, but only under the configuration it was learned
under), and forgotten by MAV_CMD_ESTIMATE_RESET, which is acknowledged like every companion
command (docs/contract.md)."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from bimppi_link import config
from bimppi_link.adaptation import Adaptation
from bimppi_link.cli import main
from bimppi_link.gcs.commands import ExitCode
from bimppi_link.learned import to_mapping
from bimppi_link.link import resume_file
from bimppi_link.protocol import (
    COMPANION_COMPID,
    MAV_CMD_ESTIMATE_RESET,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    EstimateValue,
)

from .fakes import Gcs, node_beside_fakes

SYSID = 7


def learned_mapping(vehicle: str = "adaptive") -> dict:
    """What a companion flying `vehicle` would have saved after a quarter turn."""
    cfg = config.load(vehicle)
    adaptation = Adaptation(cfg)
    push = cfg.inspection.contact_margin * cfg.vehicle.weight_n
    rate, phi = math.radians(6.0), 0.0
    for _ in range(3000):
        tau = -1.5 * math.sin(phi) + 0.012 * (push + cfg.vehicle.weight_n * math.cos(phi))
        adaptation.estimator.update(phi, rate, tau, push, 0.005)
        phi += rate * 0.005
    learned = adaptation.learned()
    assert learned is not None and learned.state.samples > 2000
    return to_mapping(learned)


def write_state(path: Path, estimate: dict | None, age_s: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"wall": time.time() - age_s, "sysid": None, "boot_ms": None,
                                "phi": None, "streaming": False, "plan": None, "job": None,
                                "estimate": estimate}), encoding="utf-8")


@contextmanager
def companion(tmp: Path, vehicle: str) -> Iterator[tuple[Gcs, Path]]:
    with node_beside_fakes(tmp, vehicle, sysid=SYSID) as (settings, gcs):
        gcs.heartbeat()
        # its statistics go out once it knows the autopilot: it answers commands from then
        assert gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=5.0)
        state = settings.resolved_state_file()
        assert state is not None
        yield gcs, state


def samples_reported(gcs: Gcs, timeout: float = 4.0) -> float | None:
    """The next LNK_ESMP (samples the estimator has used) the companion sends."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.1)
        if m is not None and m.name == EstimateValue.SAMPLES:
            return float(m.value)
    return None


def test_a_restart_keeps_the_estimate_and_the_reset_forgets_it(tmp_path: Path) -> None:
    saved = learned_mapping()
    # older than a takeover allows: the estimate is kept anyway, as a parameter would be
    write_state(tmp_path / "logs" / "state.json", saved, resume_file.MAX_AGE_S + 60.0)
    with companion(tmp_path, "adaptive") as (gcs, state):
        assert samples_reported(gcs) == saved["samples"]
        ack, texts = gcs.command((SYSID, COMPANION_COMPID), MAV_CMD_ESTIMATE_RESET)
        assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, texts
        assert any(t.startswith("ESTIMATE: reset") for t in texts), texts
        assert json.loads(state.read_text(encoding="utf-8"))["estimate"] is None
        assert samples_reported(gcs) == 0.0


def test_an_estimate_learned_under_another_configuration_is_discarded(tmp_path: Path) -> None:
    saved = learned_mapping()
    saved["under"]["vehicle"]["mass_kg"] += 0.3  # a payload the configuration now shows
    write_state(tmp_path / "logs" / "state.json", saved, 5.0)
    with companion(tmp_path, "adaptive") as (gcs, _):
        assert samples_reported(gcs) == 0.0


def test_the_reset_is_refused_where_nothing_is_identified(tmp_path: Path) -> None:
    with companion(tmp_path, "tuned") as (gcs, _):
        ack, texts = gcs.command((SYSID, COMPANION_COMPID), MAV_CMD_ESTIMATE_RESET)
        assert ack is not None and ack.result == MAV_RESULT_DENIED
        assert any(t.startswith("ESTIMATE_RESET refused: estimate: ") for t in texts), texts


def gcs_cli(port: int, *argv: str) -> int:
    return main(["gcs", *argv, "--url", f"udpout:127.0.0.1:{port}", "--target-system",
                 str(SYSID), "--wait", "3", "--timeout", "3"])


@pytest.mark.parametrize(("vehicle", "code", "printed"), [
    ("adaptive", ExitCode.ACCEPTED, "estimate reset: ACCEPTED"),
    ("tuned", ExitCode.DENIED, "estimate reset: DENIED: ESTIMATE_RESET refused: estimate: "
                               "this configuration does not identify the load on line"),
])
def test_bimppi_gcs_estimate_reset(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                   vehicle: str, code: ExitCode, printed: str) -> None:
    with companion(tmp_path, vehicle) as (gcs, _):
        assert gcs_cli(gcs.node_port, "estimate", "reset") == code
    out = capsys.readouterr()
    assert printed in out.out + out.err, out
