"""A job uploaded by the ground station's sender to a real companion node over loopback UDP
(bimppi_link/gcs/job_upload.py -> bimppi_link/link/job_link.py): the mission protocol end to
end, the companion's answer and its reason."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from bimppi_link import job
from bimppi_link.data import __file__ as data_init
from bimppi_link.gcs.commands import ExitCode
from bimppi_link.gcs.connection import GcsConnection
from bimppi_link.inspection_loop import InspectionLoop
from bimppi_link.link import job_link
from bimppi_link.protocol import COMPANION_COMPID, MAV_MISSION_TYPE_MISSION, MissionResult

from .fakes import Gcs, wait_for
from .test_node import Harness

EXAMPLE = Path(data_init).with_name("job-two-supports.yaml")


@pytest.fixture
def harness(tmp_path: Path) -> Iterator[Harness]:
    h = Harness(tmp_path)
    yield h
    h.close()


def station(harness: Harness, sysid: int = 255) -> GcsConnection:
    conn = GcsConnection(f"udpout:127.0.0.1:{harness.gcs_port}", sysid)
    assert conn.wait_companion(5.0) == harness.sysid
    return conn


def test_the_example_job_travels_and_the_companion_answers(tmp_path: Path) -> None:
    # tuned, as shipped: the paper's 15 deg tracking bound does not fit the example's gaps
    harness = Harness(tmp_path, vehicle="tuned")
    try:
        _upload_the_example(harness)
    finally:
        harness.close()


def _upload_the_example(harness: Harness) -> None:
    loaded: list[job.JobFile] = []
    real = InspectionLoop.load_job  # type: ignore[attr-defined]

    def spy(loop: InspectionLoop, j: job.JobFile) -> object:
        loaded.append(j)
        return real(loop, j)

    harness.node.loop.load_job = spy.__get__(harness.node.loop)  # type: ignore[attr-defined]
    sent = job.load(EXAMPLE)
    with station(harness) as conn:
        verdict = conn.run_upload(sent)
    # Every item arrived: the companion's job is the file's, names apart.
    assert len(loaded) == 1
    assert [s.angle_deg for s in job.stops(loaded[0].job)] == \
        [s.angle_deg for s in job.stops(sent.job)]
    assert loaded[0].pipe == sent.pipe and loaded[0].job == sent.job
    assert [k.label for k in loaded[0].keep_out] == ["keep-out 88..118 deg (keep-out 1)",
                                                     "keep-out 242..272 deg (keep-out 2)"]
    # The companion checked it (keep-out, envelope, hold) and keeps it: ACCEPTED, exit 0.
    assert verdict.exit_code == ExitCode.ACCEPTED, verdict.summary
    assert verdict.result == MissionResult.ACCEPTED
    kept = harness.node.loop.machine.job
    assert kept is not None and kept.total == 12  # the loop keeps it, to fly next


def test_a_station_the_gate_refuses_gets_denied_with_the_reason(harness: Harness) -> None:
    with station(harness, sysid=42) as conn:
        verdict = conn.run_upload(job.load(EXAMPLE))
    assert verdict.exit_code == ExitCode.DENIED
    assert verdict.result == MissionResult.DENIED
    assert verdict.reason == "JOB_LOAD refused: sysid: 42 is not the GCS (255)"


def test_an_upload_to_no_companion_names_the_step(harness: Harness) -> None:
    with station(harness) as conn:
        conn.target_sysid = 99  # a vehicle that is not there: nothing answers
        verdict = conn.run_upload(job.load(EXAMPLE), timeout_s=0.2)
    assert verdict.exit_code == ExitCode.TIMEOUT
    assert verdict.summary.endswith("no MISSION_REQUEST for item 0 (after MISSION_COUNT) "
                                    "after 6 tries, 0.2 s each from the companion")


def test_clear_all_and_another_components_items(harness: Harness) -> None:
    gcs = Gcs(harness.gcs_port)
    gcs.conn.mav.mission_clear_all_send(harness.sysid, COMPANION_COMPID,
                                        MAV_MISSION_TYPE_MISSION)
    ack = wait_for(lambda: gcs.conn.recv_match(type="MISSION_ACK", blocking=True,
                                               timeout=0.5))
    assert ack.type == MissionResult.ACCEPTED  # nothing loaded: nothing to keep
    # A MISSION_COUNT to the autopilot's component is not the companion's to answer.
    gcs.conn.mav.mission_count_send(harness.sysid, 1, 3, MAV_MISSION_TYPE_MISSION)
    assert gcs.conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True,
                               timeout=0.5) is None
    gcs.close()


def test_items_that_are_no_valid_job_are_refused_by_their_key(harness: Harness) -> None:
    """Items sent one by one as any station would: a stop off its segment is refused with
    job.py's words, the key named as for a file; a lost item is asked for again."""
    from bimppi_link.job_transfer import encode
    from bimppi_link.protocol import JobItem

    items = list(encode(job.load(EXAMPLE)))
    first_stop = next(i for i, it in enumerate(items) if it.command == JobItem.STOP)
    gcs = Gcs(harness.gcs_port)
    gcs.conn.mav.mission_count_send(harness.sysid, COMPANION_COMPID, len(items),
                                    MAV_MISSION_TYPE_MISSION)
    texts: list[str] = []
    answer = None
    dropped_once = False
    while answer is None:
        m = gcs.conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK", "STATUSTEXT"],
                                blocking=True, timeout=5.0)
        assert m is not None, "the companion stopped answering"
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.get_type() == "MISSION_ACK":
            answer = m
        elif m.seq == 2 and not dropped_once:
            dropped_once = True  # "lose" item 2: the companion must ask for it again
        else:
            it = items[m.seq]
            p1 = 100.0 if m.seq == first_stop else it.param1
            gcs.conn.mav.mission_item_int_send(harness.sysid, COMPANION_COMPID, m.seq,
                                               it.frame, it.command, 0, 0, p1, it.param2,
                                               it.param3, it.param4, 0, 0, it.z,
                                               MAV_MISSION_TYPE_MISSION)
    gcs.close()
    assert dropped_once
    assert answer.type == MissionResult.INVALID
    assert "".join(texts).startswith("JOB_LOAD refused: job.segments[1].stops_deg[0]: 100 deg "
                                     "is not on the segment 80 -> 280 deg")


# --- the shell's decisions, without sockets ---------------------------------------------------
class Wire:
    """Stands in for a link: records what the JobLink sends on it."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, tuple[object, ...]]] = []
        self.mav = self

    def __getattr__(self, name: str) -> object:
        if not name.endswith("_send"):
            raise AttributeError(name)
        return lambda *args: self.sent.append((name, args))


class Msg:
    def __init__(self, kind: str, src: int = 255, **fields: object) -> None:
        self.kind, self.src = kind, src
        self.target_system, self.target_component = 7, COMPANION_COMPID
        self.mission_type = MAV_MISSION_TYPE_MISSION
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self.kind

    def get_srcSystem(self) -> int:  # noqa: N802 (pymavlink's name)
        return self.src

    def get_srcComponent(self) -> int:  # noqa: N802
        return 190


class Loop:
    def __init__(self, clear: object) -> None:
        self.clear = clear

    def clear_job(self) -> object:
        return self.clear


def shell(loop: object, gcs_sysid: int = 255) -> tuple[job_link.JobLink, Wire, list[str]]:
    from bimppi_link.link.command_gate import CommandGate

    wire, texts = Wire(), []
    link = job_link.JobLink(loop, CommandGate(gcs_sysid, wire, None),  # type: ignore[arg-type]
                            lambda _sev, text, _conn: texts.append(text))
    return link, wire, texts


def test_clear_all_is_the_loops_to_refuse() -> None:
    from bimppi_link.events import Guard, deny

    link, wire, texts = shell(Loop(deny(Guard.PLAN, "a job runs: abort it first")))
    assert link.handle(Msg("MISSION_CLEAR_ALL"), wire, 7, 0.0)
    assert wire.sent == [("mission_ack_send", (255, 190, MissionResult.DENIED,
                                               MAV_MISSION_TYPE_MISSION))]
    assert texts == ["JOB_CLEAR refused: plan: a job runs: abort it first"]
    wire.sent.clear()
    assert link.handle(Msg("MISSION_CLEAR_ALL", mission_type=1), wire, 7, 0.0)  # fence
    assert wire.sent == [("mission_ack_send", (255, 190, MissionResult.UNSUPPORTED, 1))]


def test_the_gate_refuses_a_start_but_stays_silent_to_items() -> None:
    link, wire, texts = shell(Loop(None), gcs_sysid=200)
    assert link.handle(Msg("MISSION_COUNT", count=3), wire, 7, 0.0)
    assert wire.sent == [("mission_ack_send", (255, 190, MissionResult.DENIED,
                                               MAV_MISSION_TYPE_MISSION))]
    assert texts == ["JOB_LOAD refused: sysid: 255 is not the GCS (200)"]
    wire.sent.clear()
    assert link.handle(Msg("MISSION_ITEM_INT", seq=0), wire, 7, 0.0)
    assert wire.sent == [] and not link.receiver.receiving
    # Not addressed to the companion, or not a transfer message: not taken.
    assert not link.handle(Msg("MISSION_COUNT", count=3, target_component=1), wire, 7, 0.0)
    assert not link.handle(Msg("MISSION_REQUEST_LIST"), wire, 7, 0.0)


def test_another_stations_items_are_not_this_transfers() -> None:
    link, wire, _texts = shell(Loop(None), gcs_sysid=255)
    link.handle(Msg("MISSION_COUNT", count=3), wire, 7, 0.0)
    wire.sent.clear()
    link.gate.gcs_sysid = 254  # as if both were admitted: only the uploading one counts
    link.handle(Msg("MISSION_ITEM_INT", src=254, seq=0), wire, 7, 0.0)
    assert wire.sent == [] and link.receiver.receiving


def test_what_the_loops_answer_becomes() -> None:
    from bimppi_link.events import ACCEPTED, Guard, busy, deny

    assert job_link.mission_result(ACCEPTED) is MissionResult.ACCEPTED
    assert job_link.mission_result(busy("a plan runs")) is MissionResult.DENIED
    assert job_link.mission_result(deny(Guard.PLAN, "a job runs")) is MissionResult.DENIED
    assert job_link.mission_result(deny(Guard.ENVELOPE, "segment 1 at 200 deg")) is \
        MissionResult.INVALID


def test_bimppi_gcs_job_load_against_a_real_node_that_accepts(
        harness: Harness, capsys: pytest.CaptureFixture[str]) -> None:
    """The command line through the real node's shell, with a loop that takes the job (the
    acceptance path: MISSION_ACK ACCEPTED, exit 0)."""
    from bimppi_link.cli import main
    from bimppi_link.events import ACCEPTED

    taken: list[job.JobFile] = []
    harness.node.loop.load_job = lambda j: taken.append(j) or ACCEPTED  # type: ignore
    url = f"udpout:127.0.0.1:{harness.gcs_port}"
    assert main(["gcs", "job", "load", str(EXAMPLE), "--url", url]) == ExitCode.ACCEPTED
    assert "job load 'two supports, twelve stops' (12 stops): ACCEPTED" in \
        capsys.readouterr().out
    assert len(taken) == 1 and taken[0].job == job.load(EXAMPLE).job


def test_a_job_the_companion_cannot_fly_comes_back_refused_with_its_reason(
        harness: Harness) -> None:
    # The harness's companion flies the paper's weights: its 15 deg tracking bound, the
    # clearance a move keeps from a sector, does not fit between the example's end stops
    # and its supports (docs/jobs.md).
    with station(harness) as conn:
        verdict = conn.run_upload(job.load(EXAMPLE))
    assert verdict.exit_code == ExitCode.DENIED
    assert verdict.result == MissionResult.INVALID
    assert verdict.reason.startswith("JOB_LOAD refused: keep-out: segment 0 at "), verdict.reason
    assert "keep-out 88..118 deg (keep-out 1) or its 15 deg clearance" in verdict.reason
