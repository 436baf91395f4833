"""The resume file: what the inspection loop says to keep, written and read back."""

from __future__ import annotations

import json
import math
import time
from importlib import resources
from pathlib import Path

import yaml

from bimppi_link import job
from bimppi_link.inspection_loop import ResumeState, SavedJob
from bimppi_link.link import resume_file
from bimppi_link.plans import make_plan
from bimppi_link.protocol import JobState


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "state.json"
    state = ResumeState(7, 12_345, 6.5, True, make_plan(0, 6, -1, 0.0, 20, math.radians(15)))
    resume_file.write(path, state)
    assert resume_file.read(path) == state
    resume_file.write(path, ResumeState(None, None, None, False, None))
    assert resume_file.read(path) == ResumeState(None, None, None, False, None)


def test_old_unreadable_or_malformed_files_are_ignored(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    assert resume_file.read(path) is None  # none yet
    path.write_text("{not json")
    assert resume_file.read(path) is None
    path.write_text(json.dumps({"wall": time.time() - resume_file.MAX_AGE_S - 1, "sysid": 7}))
    assert resume_file.read(path) is None  # too old: a new inspection
    path.write_text(json.dumps({"wall": "soon"}))
    assert resume_file.read(path) is None
    path.write_text(json.dumps({"wall": time.time(), "sysid": True, "boot_ms": 1.5,
                                "phi": "x", "plan": {"kind": 9, "rate": 1, "direction": 1,
                                                     "end": 0}}))
    assert resume_file.read(path) == ResumeState(None, None, None, False, None)


def _example_job() -> job.JobFile:
    return job.from_mapping(yaml.safe_load(resources.files("bimppi_link.data")
                                           .joinpath("job-two-supports.yaml")
                                           .read_text("utf-8")))


def test_a_job_and_its_stops_done_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    # with the arcs covered so far: a restarted companion's coverage goes on from them
    saved = SavedJob(_example_job(), (0, 1, 2), JobState.PAUSED, "by the operator",
                     ((0.0, 0.7), (0.7, 0.35)))
    state = ResumeState(7, 12_345, 1.2, True, None, saved)
    resume_file.write(path, state)
    assert resume_file.read(path) == state


def test_a_bad_job_in_the_file_is_ignored_and_the_rest_kept(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    resume_file.write(path, ResumeState(7, 1, 0.5, True, None,
                                        SavedJob(_example_job(), (0,), JobState.RUNNING)))
    data = json.loads(path.read_text())
    for bad in ({**data["job"], "done": [0, "x"]}, {**data["job"], "state": 42},
                {**data["job"], "job": {"pipe": {"diameter_m": 5}}},
                {**data["job"], "swept": [[0.0, "x"]]}, {**data["job"], "swept": [[0.1]]},
                "job"):
        path.write_text(json.dumps({**data, "job": bad}))
        assert resume_file.read(path) == ResumeState(7, 1, 0.5, True, None, None), bad


def _learned():
    from bimppi_link import config
    from bimppi_link.adaptation import Adaptation

    cfg = config.load("adaptive")
    adaptation = Adaptation(cfg)
    push = cfg.inspection.contact_margin * cfg.vehicle.weight_n
    for k in range(600):
        phi = k * 0.0005
        adaptation.estimator.update(phi, 0.1, -1.4 * math.sin(phi) + 0.1, push, 0.005)
    learned = adaptation.learned()
    assert learned is not None
    return learned


def test_the_learned_estimate_outlives_a_takeover(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    learned = _learned()
    state = ResumeState(7, 12_345, 6.5, True, None, None, learned)
    resume_file.write(path, state)
    assert resume_file.read(path) == state
    data = json.loads(path.read_text())
    data["wall"] = time.time() - resume_file.MAX_AGE_S - 1
    path.write_text(json.dumps(data))
    # too old to take the inspection over, not too old for what was learned
    assert resume_file.read(path) == ResumeState(None, None, None, False, None, None, learned)


def test_a_bad_estimate_is_ignored_and_the_rest_read(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    resume_file.write(path, ResumeState(7, 12_345, 6.5, True, None, None, _learned()))
    data = json.loads(path.read_text())
    data["estimate"]["theta"] = [0.0, 1.0]
    path.write_text(json.dumps(data))
    assert resume_file.read(path) == ResumeState(7, 12_345, 6.5, True, None)
    data["wall"] = time.time() - resume_file.MAX_AGE_S - 1
    path.write_text(json.dumps(data))
    assert resume_file.read(path) is None
