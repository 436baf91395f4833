"""The pure parts of the performance benchmarks: MAVLink ids in a datagram, the latency /
skip / gap accounting, the README section's replacement, issue 14's end-to-end summary.
Nothing here times anything."""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import bench_scripts
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bimppi_link.link.logs import SAMPLE_COLUMNS

bench = bench_scripts.load


def _attitude(mav: Any) -> bytes:
    return bytes(mav.attitude_encode(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav))


def _frame(mav: Any) -> bytes:
    return bytes(mav.set_actuator_control_target_encode(5, 3, 1, 1, [0.0] * 8).pack(mav))


def test_message_ids_in_v1_v2_and_signed_datagrams() -> None:
    probe = bench("probe")
    v2 = mavlink2.MAVLink(None, 1, 1)
    v1 = mavlink1.MAVLink(None, 1, 1)
    assert probe.message_ids(_attitude(v2)) == [30]
    assert probe.message_ids(_attitude(v2) + _frame(v2)) == [30, 139]
    assert probe.message_ids(_attitude(v1) + _frame(v2)) == [30, 139]
    signed = mavlink2.MAVLink(None, 1, 1)
    signed.signing.secret_key = bytes(32)
    signed.signing.sign_outgoing = True
    assert probe.message_ids(_frame(signed) + _attitude(v2)) == [139, 30]
    assert probe.message_ids(b"garbage" + _attitude(v2)) == []
    assert probe.message_ids(b"") == []


@given(st.binary(max_size=300))
def test_message_ids_never_raise_on_junk(data: bytes) -> None:
    bench("probe").message_ids(data)


def test_recorder_latency_gaps_and_skips() -> None:
    rec = bench("probe").Recorder()
    rec.on_attitude(1.000)
    rec.on_frame(1.0005)  # answered in 0.5 ms
    rec.on_attitude(1.0025)  # never answered: the next one comes first
    rec.on_attitude(1.0050)
    rec.on_frame(1.0060)
    s = rec.summary()
    assert s["attitudes"] == 3 and s["answered"] == 2 and s["skipped"] == 1
    assert rec.latencies_ms == pytest.approx([0.5, 1.0])
    assert s["longest_gap_ms"] == pytest.approx(5.5)
    assert s["longest_attitude_gap_ms"] == pytest.approx(2.5)
    assert s["skipped_pct"] == pytest.approx(100 / 3)


def test_two_attitudes_together_with_two_frames_are_both_answered() -> None:
    rec = bench("probe").Recorder()
    rec.on_attitude(1.0)
    rec.on_attitude(1.0001)  # bunched by the sender
    rec.on_frame(1.0004)
    rec.on_frame(1.0005)
    s = rec.summary()
    assert s["skipped"] == 0 and s["unanswered"] == 1 and s["extra_frames"] == 1
    assert s["attitudes_bunched"] == 1


def test_only_attitudes_sent_together_count_as_bunched() -> None:
    rec = bench("probe").Recorder()
    for t in (1.0, 1.0025, 1.0026, 1.0051, 1.0100, 1.0101, 1.0102):
        rec.on_attitude(t)
    assert rec.summary()["attitudes_bunched"] == 3


def test_gap_histogram_bins_by_upper_edge() -> None:
    hist = bench("probe").gap_histogram([2.5, 2.6, 20.0, 100.0, 100.1, 0.1])
    assert hist == {"<=2.5": 2, "<=5": 1, "<=10": 0, "<=20": 1, "<=50": 0, "<=100": 1,
                    ">100": 1}


def test_user_and_kernel_ticks_are_read_past_a_command_name_with_spaces() -> None:
    probe = bench("probe")
    # fields 14 and 15 (utime, stime) are 113 and 11; the name holds ") (" and spaces
    stat = ("30125 (py thon) (x) S 30100 30125 30100 0 -1 4194560 2120 0 0 0 113 11 0 0 "
            "20 0 4 0 96000 300000000 9000")
    assert probe.user_kernel_ticks(stat) == (113, 11)
    assert probe.kernel_share(113, 11) == 11 / 124
    assert math.isnan(probe.kernel_share(0, 0))


def test_the_kernel_share_of_this_process_is_read_from_proc() -> None:
    probe = bench("probe")
    user, kernel = probe.cpu_ticks(os.getpid())
    assert user > 0 and kernel >= 0  # this test run has used CPU already


def test_together_measures_the_companion_and_the_echo_over_the_same_window(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Each stand-in measurement waits for the other to have begun: run one after the
    other, the first would wait in vain (its row then says so)."""
    e2e = bench("e2e")
    began = {"companion": threading.Event(), "echo": threading.Event()}

    def ready(me: str, other: str, cpu_us: float) -> Any:
        @contextlib.contextmanager
        def up(_rate: float, _share: float | None = None, **_kw: Any) -> Iterator[Any]:
            def measure(seconds: float) -> dict[str, Any]:
                began[me].set()
                overlapped = began[other].wait(timeout=30.0)
                return {"seconds": seconds, "overlapped": overlapped, "p50_ms": 1.0,
                        "cpu_us_per_answer": cpu_us}
            yield measure
        return up

    monkeypatch.setattr(e2e, "companion_ready", ready("companion", "echo", 300.0))
    monkeypatch.setattr(e2e, "echo_ready", ready("echo", "companion", 200.0))
    row = e2e.together(400.0, 2.0)
    assert row["companion"]["overlapped"] and row["echo"]["overlapped"]
    assert row["ratio"] == {"p50_ms": 1.0, "cpu_us_per_answer": 1.5}
    assert row["together"] is True


def test_e2e_flies_the_companion_with_the_vehicle_configuration_asked_for(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    e2e = bench("e2e")
    made: list[dict[str, Any]] = []
    monkeypatch.setattr(e2e, "Session", lambda _out, **kw: made.append(kw))
    e2e.session(tmp_path, 400.0, None, None, 5.0)
    e2e.session(tmp_path, 400.0, None, None, 5.0, vehicle_config="adaptive")
    assert [kw["vehicle_config"] for kw in made] == ["tuned", "adaptive"]


def test_percentile_nearest_rank() -> None:
    probe = bench("probe")
    assert probe.percentile([3.0, 1.0, 2.0], 0.5) == 2.0
    assert probe.percentile(list(map(float, range(101))), 0.99) == 99.0
    assert probe.percentile([], 0.5) != probe.percentile([], 0.5)  # nan


def test_quota_refuses_bad_shares() -> None:
    quota = bench("quota")
    with pytest.raises(ValueError, match="share"):
        quota.CpuQuota(1, 0.0)
    with pytest.raises(ValueError, match="poll"):
        quota.CpuQuota(1, 0.5, period_s=0.001, poll_s=0.002)


def test_readme_section_is_replaced_between_its_markers_only() -> None:
    run = bench("run")
    text = f"# t\nbefore\n{run.README_BEGIN}\nold\n{run.README_END}\nafter\n"
    new = f"{run.README_BEGIN}\nnew table\n{run.README_END}\n"
    assert run.replace_section(text, new) == \
        f"# t\nbefore\n{run.README_BEGIN}\nnew table\n{run.README_END}\nafter\n"
    with pytest.raises(SystemExit, match="marker"):
        run.replace_section("# no markers\n", new)


def test_the_same_window_ratios_get_their_line_when_measured() -> None:
    run = bench("run")
    res = json.loads((Path(bench_scripts.BENCH) / "results.json").read_text())
    res.pop("together", None)
    assert "--together" not in run.markdown(res)
    res["together"] = {"rate_hz": 400.0, "seconds": 10.0, "ratio": {
        "cpu_us_per_answer": run.spread([1.84, 1.69, 1.80]),
        "p50_ms": run.spread([1.5, 1.6, 1.7])}}
    assert "(`e2e.py --together`), 400 Hz, 3 runs of 10 s: CPU per answer 1.80 " \
        "(1.69–1.84)×, p50 1.60 (1.50–1.70)×." in run.markdown(res)


def test_pair_rows_spread_both_answerers_and_their_ratios() -> None:
    run = bench("run")
    runs = [{"companion": {"p50_ms": c}, "echo": {"p50_ms": e}, "ratio": {"p50_ms": c / e}}
            for c, e in ((0.375, 0.25), (0.5, 0.25), (0.75, 0.5))]
    row = run._pair_rows(400.0, 10.0, runs)
    assert (row["rate_hz"], row["seconds"]) == (400.0, 10.0)
    assert row["companion"]["p50_ms"]["median"] == 0.5
    assert row["echo"]["p50_ms"]["median"] == 0.25
    assert (row["ratio"]["p50_ms"]["min"], row["ratio"]["p50_ms"]["max"]) == (1.5, 2.0)
    assert row["ratio"]["cpu_pct"]["runs"] == []  # not measured: an empty spread


def test_spread_reports_median_and_range_and_ignores_nan() -> None:
    s = bench("run").spread([3.0, float("nan"), 1.0, 2.0])
    assert (s["median"], s["min"], s["max"]) == (2.0, 1.0, 3.0)


@pytest.mark.parametrize("vehicle_config", ["tuned", "adaptive"])
def test_bench_sample_answers_every_sample_and_its_echo_sets_the_delay(
        vehicle_config: str) -> None:
    """benchmarks/bench_sample.py drives a real node on loopback: it streams in I, answers
    every sample with one frame, and the echoes it plays reach the delay estimator (its
    CPU figures are only checked to exist, the part before the send to be within the
    round)."""
    row = bench("bench_sample").measure(samples=60, repeat=2, delay_ms=10.0,
                                        vehicle_config=vehicle_config)
    assert "error" not in row, row.get("error")
    assert row["samples"] == 120 and row["frames"] == 120
    # Frames applied 10 ms after their sample, by the samples' own clock: that estimate.
    assert row["delay_estimate_ms"] == pytest.approx(10.0, abs=1e-6)
    assert len(row["mean_us"]) == len(row["p50_us"]) == len(row["to_send_p50_us"]) == 2
    assert all(v > 0 for v in row["mean_us"] + row["p50_us"] + row["to_send_p50_us"])
    assert all(s <= r for s, r in zip(row["to_send_p50_us"], row["p50_us"], strict=True))


@pytest.mark.parametrize("cold", [False, True])
def test_bench_sample_parts_answer_every_sample_and_keep_the_stand_ins_in_place(
        cold: bool) -> None:
    """--parts (and --cold): the companion, its two stand-ins and the echo each give a
    figure a round, and the stand-ins still answer every sample with a frame (the path
    measured is the answering one); no figure is judged."""
    bench_sample = bench("bench_sample")
    row = bench_sample.measure_parts(samples=40, repeat=2, delay_ms=10.0, cold=cold)
    assert "error" not in row, row.get("error")
    assert row["cold"] is cold
    assert row["samples"] == 80
    assert set(row["p50_us"]) == set(bench_sample.PARTS)
    assert all(len(v) == 2 and all(x > 0 for x in v) for v in row["p50_us"].values())


def test_compiled_core_tallies_a_pytest_run_by_its_errors() -> None:
    out = "\n".join([
        "..F.F", "E       TypeError: interpreted classes cannot inherit from compiled",
        "E   TypeError: interpreted classes cannot inherit from compiled",
        "E       assert 1 == 2", "E       TypeError: int object expected; got float",
        "=== 2 failed, 3 passed in 1.00s ==="])
    passed, failed, top = bench("compiled_core").tally(out)
    assert (passed, failed) == (3, 2)
    assert top == ["2 x TypeError: interpreted classes cannot inherit from compiled",
                   "1 x TypeError: int object expected; got float"]
    assert bench("compiled_core").tally("") == (0, 0, [])


def test_long_frame_gaps_are_kept_with_their_times() -> None:
    probe = bench("probe")
    rec = probe.Recorder()
    for t in (1.0, 1.0025, 1.0300, 1.0325, 1.0500):  # gaps 2.5, 27.5, 2.5, 17.5 ms
        rec.on_attitude(t - 0.0002)
        rec.on_frame(t)
    gaps = rec.summary()["long_gaps"]
    assert [g[0] for g in gaps] == pytest.approx([1.0300, 1.0500])
    assert [g[1] for g in gaps] == pytest.approx([27.5, 17.5])
    assert all(g[1] > probe.LONG_GAP_MS for g in gaps)


def test_steal_is_set_beside_the_gaps_it_fell_in() -> None:
    gaps = bench("gaps")
    steals = [(10.00, 20.0), (10.50, 10.0), (30.0, 40.0)]
    found = gaps.steal_during_gaps([[10.02, 24.0], [20.0, 15.0]], steals, slack_s=0.05)
    assert [g["steal_ms"] for g in found] == [20.0, 0.0]  # 10.50 is outside the first
    assert found[0]["gap_ms"] == 24.0 and found[1]["end_s"] == 20.0
    assert gaps.steal_jiffies() >= 0


def _kept_run(root: Path, name: str, error_deg: float, rows: list[tuple[float, float, float]],
              ) -> None:
    """A folder as `adaptive_e2e.py --out` keeps it: result.json and the companion's samples
    (rows: t s, reference deg, error deg, all in I-PLAN)."""
    run = root / name
    (run / "companion").mkdir(parents=True)
    (run / "result.json").write_text(json.dumps(
        {"max_abs_error_deg": error_deg, "completed": True, "outcome": "passed"}))
    lines = [",".join(SAMPLE_COLUMNS)]
    for t, ref, e in rows:
        given = {"t_s": t, "phi_ref_rad": math.radians(ref), "error_rad": math.radians(e),
                 "state": "I-PLAN", "boot": 1}
        lines.append(",".join(str(given.get(name, 0.0)) for name in SAMPLE_COLUMNS))
    (run / "companion" / "samples-1.csv").write_text("\n".join(lines) + "\n")


def test_adaptive_e2e_summarizes_kept_runs_with_where_their_largest_errors_were(
        tmp_path: Path) -> None:
    e2e = bench("adaptive_e2e")
    assert [e2e.stretch(a) for a in (0.5, 6.4, 6.5, 81.0, 200.0, 361.0)] == [
        "breakaway", "breakaway", "early slip", "switch", "elsewhere", "breakaway"]
    _kept_run(tmp_path, "adaptive-nominal-seed1-batch1", 0.8,
              [(10.0, 0.0, 0.1), (11.0, 1.2, -0.8), (12.0, 81.0, 0.3)])
    _kept_run(tmp_path, "adaptive-nominal-seed2-batch1", 1.4,
              [(10.0, 0.0, 0.1), (20.0, 80.0, 1.4)])
    _kept_run(tmp_path, "adaptive-perturbed-seed1-batch1", 3.5, [(0.0, 12.0, -3.5)])
    kept = e2e.kept_runs([tmp_path])
    assert set(kept) == {("nominal", "adaptive"), ("perturbed", "adaptive")}
    assert kept[("nominal", "adaptive")][1]["largest_at"] == pytest.approx((80.0, 10.0))
    line = e2e.summary("nominal", "adaptive", kept[("nominal", "adaptive")])
    assert "median 1.10 deg" in line and "within 1.0 deg: 1 of 2" in line
    assert line.endswith("largest at: breakaway 1, switch 1")
    line = e2e.summary("perturbed", "adaptive", kept[("perturbed", "adaptive")])
    assert "within 3.0 deg: 0 of 1" in line and line.endswith("early slip 1")


def test_adaptive_e2e_plots_the_kept_runs_of_each_folder(tmp_path: Path, capsys: Any) -> None:
    e2e = bench("adaptive_e2e")
    for tree in ("before", "after"):
        _kept_run(tmp_path / tree, "adaptive-nominal-seed1-batch1", 0.8,
                  [(10.0, 0.0, 0.1), (11.0, 1.2, -0.8)])
        _kept_run(tmp_path / tree, "adaptive-perturbed-seed1-batch1", 2.0,
                  [(10.0, 0.0, 0.3), (11.0, 80.0, 2.0)])
    png = tmp_path / "e.png"
    assert e2e.main(["--summarize", str(tmp_path / "before"), str(tmp_path / "after"),
                     "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"plot: {png}" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        e2e.main(["--plot", str(png)])  # nothing to draw without kept folders
    assert "--plot needs --summarize" in capsys.readouterr().err


def test_adaptive_e2e_refuses_to_fly_into_a_used_folder(tmp_path: Path) -> None:
    # A companion started where another one ran reads its state file: a warm start
    # counted as a cold run.
    e2e = bench("adaptive_e2e")
    used = tmp_path / "adaptive-nominal-seed1-batch1"
    used.mkdir()
    with pytest.raises(SystemExit, match="already holds a run"):
        e2e.fly("adaptive", "nominal", 1, 1.0, used)


def test_adaptive_e2e_summarize_names_what_it_could_not_read(tmp_path: Path,
                                                              capsys: Any) -> None:
    e2e = bench("adaptive_e2e")
    for argv, said in (([str(tmp_path / "absent")], "not a folder"),
                       ([str(tmp_path)], "no kept runs")):
        with pytest.raises(SystemExit):
            e2e.main(["--summarize", *argv])
        assert said in capsys.readouterr().err
