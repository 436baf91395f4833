"""On-line identification end to end (issue 14): the companion with data/adaptive.yaml on
the perturbed SITL vehicle (0.3 kg payload, friction x2) identifies its gravity torque
during a plan, switches to the re-scheduled law, and the ground station sees it."""

from __future__ import annotations

import math
from pathlib import Path

from bimppi_link.demo_scenario import scenario_yaml
from bimppi_link.harness import Session
from bimppi_link.protocol import CompanionValue, EstimateValue

ROOT = Path(__file__).resolve().parents[2]
PERTURBED = ROOT / "sitl" / "configs" / "payload-friction2.yaml"
TRUE_MGR = 1.3454 * 9.81 * 0.1202  # N m: sitl/configs/payload-vehicle.yaml's m g r
SPEEDUP = 3.0


def test_the_companion_identifies_the_payload_and_reports_it(tmp_path: Path) -> None:
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(scenario_yaml("full"), encoding="utf-8")
    s = Session(tmp_path / "run", scenario=scenario, seed=1, speedup=SPEEDUP,
                vehicle_config="adaptive", sitl_config=PERTURBED, lockstep_s=1.0)
    try:
        gcs = s.gcs
        assert gcs.wait(lambda x: EstimateValue.SAMPLES in x.named, s.wall(30))
        # Nothing learned yet: the configured law.
        assert gcs.wait(lambda x: x.named.get(EstimateValue.GRAVITY) == 0.0, 1.0)
        ok, why = s.start_plan(0, 6.0)
        assert ok, why
        # Past where the data separate gravity from friction (adaptive.min_gravity_excitation,
        # about 74 deg from the top) and a little more.
        assert gcs.wait(lambda x: x.named.get(CompanionValue.PHI, 0.0) > math.radians(110.0),
                        s.wall(60))
        named: dict[str, float] = {}

        def cancelled(seen: object) -> bool:
            named.update(seen.named)  # type: ignore[attr-defined]
            return named.get(EstimateValue.GRAVITY) == 1.0

        assert gcs.wait(cancelled, s.wall(10)), named
        assert int(named[EstimateValue.TRUSTED]) & 0b110 == 0b110  # Gs and Gc
        assert abs(named[EstimateValue.MGR] - TRUE_MGR) < 0.1 * TRUE_MGR
        # Values arrive once a second in separate messages, so the count read with the switch
        # may be a second old (896 was seen once); 500 samples is 2.5 s at 200 Hz.
        assert named[EstimateValue.SAMPLES] > 500
    finally:
        s.close()
