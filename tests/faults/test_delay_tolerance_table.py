"""benchmarks/delay_tolerance.py's pure parts: the grid, the per-cell summary, the table."""

from __future__ import annotations

from types import ModuleType

import bench_scripts
import pytest


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_scripts.load("delay_tolerance")


def test_grid_is_every_loss_with_every_delay(bench: ModuleType) -> None:
    cells = bench.grid([0, 10], [0, 25, 50])
    assert [(c.loss_pct, c.delay_ms) for c in cells] == [
        (0, 0), (0, 25), (0, 50), (10, 0), (10, 25), (10, 50)]
    imp = bench.Cell(10, 25).impairment(jitter_ms=5, duplicate_pct=2)
    assert imp.drop == pytest.approx(0.10) and imp.duplicate == pytest.approx(0.02)
    assert imp.delay_ms == (25, 30)


def test_summary_counts_and_worst_error(bench: ModuleType) -> None:
    runs = [{"completed": True, "max_abs_error_deg": 2.0, "lost_contact": False,
             "autopilot_holds": 0, "failures": [], "max_abs_error_past_breakaway_deg": 1.2},
            {"completed": True, "max_abs_error_deg": 3.5, "lost_contact": False,
             "autopilot_holds": 1, "failures": ["error_bound", "autopilot_held"],
             "max_abs_error_past_breakaway_deg": 1.6},
            {"completed": False, "max_abs_error_deg": None, "lost_contact": True,
             "autopilot_holds": 2, "failures": ["not_completed", "contact_lost"]}]
    row = bench.summarise(bench.Cell(20, 50), runs, 3.0)
    assert row == {"loss_pct": 20, "delay_ms": 50, "runs": 3, "worst_max_abs_error_deg": 3.5,
                   "worst_past_breakaway_deg": 1.6, "completed_within_bound": 1,
                   "contact_lost": 1, "autopilot_holds": 3,
                   "failures": ["not_completed", "contact_lost", "error_bound",
                                "autopilot_held"]}
    text = bench.table([row], 3.0)
    assert "within 3 deg" in text.splitlines()[0]
    assert text.splitlines()[-1].split() == [
        "20", "50", "3.50", "1.60", "1/3", "1/3", "3", "not_completed,contact_lost,error_bound,"
                                                "autopilot_held"]
