"""`bimppi demo --job`: the verdict from the SITL's records (pure), and a bad job file
refused before anything starts."""

from __future__ import annotations

import argparse
import math
from importlib import resources
from pathlib import Path

import yaml

from bimppi_link import job
from bimppi_link.demo import register
from bimppi_link.demo_job import judge_job
from bimppi_link.gcs.coverage import StopRecord


def _example() -> job.JobFile:
    return job.from_mapping(yaml.safe_load(resources.files("bimppi_link.data")
                                           .joinpath("job-two-supports.yaml")
                                           .read_text("utf-8")))


def _records(j: job.JobFile) -> list[StopRecord]:
    return [StopRecord(s.index, s.pass_index, s.segment, s.angle_deg, s.angle_deg, 0.0, 1.0,
                       "camera image 0") for s in job.stops(j.job)]


def _captures(j: job.JobFile, off: float = 0.0) -> dict[int, float]:
    # the SITL logs the unwrapped roll: 350 deg is -10 there
    return {s.index + 1: (s.angle_deg + 180.0) % 360.0 - 180.0 + off for s in job.stops(j.job)}


def test_a_clean_flight_passes() -> None:
    j = _example()
    v = judge_job(j, [math.radians(a) for a in range(0, 80)], _captures(j, 0.4), _records(j))
    assert v.passed and v.captured == tuple(range(12)) and v.sector_samples == 0
    assert abs(v.worst_capture_error_deg - 0.4) < 1e-9


def test_each_failure_is_named() -> None:
    j = _example()
    captures = _captures(j)
    del captures[3]
    captures[5] += 1.5  # stop 4 captured 1.5 deg off
    truth = [math.radians(100.0), math.radians(-100.0), 0.0]  # inside each support once
    v = judge_job(j, truth, captures, _records(j)[:-1])
    assert not v.passed
    assert v.problems == ("stops never captured: [2]",
                          "stops captured outside ±1 deg: [4]",
                          "2 truth samples inside a keep-out sector",
                          f"the stops CSV holds {list(range(11))}, not every stop once in order")


def test_a_bad_job_file_is_refused_before_anything_starts(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "job.yaml"
    bad.write_text("pipe: {diameter_m: 2}\njob: {segments: []}\n")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["demo", "--job", str(bad), "--out", str(tmp_path / "out")])
    assert args.func(args) == 2
    assert "pipe.diameter_m" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()
