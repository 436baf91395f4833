"""The job on the wire (bimppi_link/job_transfer.py): items <-> job, and both ends of the
mission upload, every branch including lost messages."""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link import job
from bimppi_link.data import __file__ as data_init
from bimppi_link.job_transfer import (
    JobReceiver,
    JobSender,
    JobTransferError,
    MissionItem,
    Received,
    RequestItem,
    SendAck,
    SendCount,
    SendItem,
    decimal,
    decode,
    encode,
    float32,
    keep_out_name,
    to_mapping,
)
from bimppi_link.protocol import (
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_MISSION,
    MISSION_RETRIES,
    MISSION_TIMEOUT_S,
    JobItem,
    MissionResult,
)
from bimppi_link.schema import ConfigError, load_yaml

EXAMPLE = str(__import__("pathlib").Path(data_init).with_name("job-two-supports.yaml"))
FENCE = 1  # MAV_MISSION_TYPE_FENCE


def as_sent(j: job.JobFile) -> job.JobFile:
    """What the companion makes of `j`: names do not travel."""
    return dataclasses.replace(j, name="", keep_out=tuple(
        dataclasses.replace(k, name=keep_out_name(i)) for i, k in enumerate(j.keep_out)))


# --- encode / decode ------------------------------------------------------------------------
quarter = st.integers(-1440, 1440).map(lambda k: k / 4)  # exact in float32: angles


def f32(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Numbers as a file holds them: six significant digits at most."""
    scale = 10 ** (5 - math.floor(math.log10(hi)))
    return st.integers(math.ceil(lo * scale), math.floor(hi * scale)).map(
        lambda k: k / scale)


@st.composite
def jobs(draw: Any) -> job.JobFile:
    """Random valid jobs, every number of up to six significant digits."""
    keep_out = []
    for _ in range(draw(st.integers(0, 3))):
        start = draw(quarter)
        width = draw(st.integers(1, 359 * 4)) / 4
        keep_out.append({"from_deg": start, "to_deg": job.position(start + width)})
    here = draw(quarter)
    segments: list[dict[str, Any]] = []
    for _ in range(draw(st.integers(1, 4))):
        direction = draw(st.sampled_from([1, -1]))
        sweep_q = draw(st.integers(1, 359 * 4))
        to = job.position(here + direction * sweep_q / 4)
        seg: dict[str, Any] = {"from_deg": here, "to_deg": to, "direction": direction,
                               "rate_deg_s": draw(f32(0.5, 90.0))}
        kind = draw(st.sampled_from(["none", "every", "list"]))
        if kind == "every":
            seg["stop_every_deg"] = draw(f32(1.0, 360.0))
        elif kind == "list":
            along = sorted(draw(st.sets(st.integers(0, sweep_q), max_size=5)))
            seg["stops_deg"] = [job.position(here + direction * a / 4) for a in along]
        segments.append(seg)
        here = to
    closed = job.position(here) == job.position(segments[0]["from_deg"])
    mapping = {
        "name": draw(st.text(max_size=10)),
        "pipe": {"diameter_m": draw(f32(0.16, 0.36)),
                 "gear_height_m": draw(st.none() | f32(0.001, 0.5))},
        "keep_out": [dict(k, name=draw(st.text(max_size=5))) for k in keep_out],
        "job": {"segments": segments,
                "passes": draw(st.integers(1, 20)) if closed else 1,
                "dwell": {"tolerance_deg": draw(f32(0.05, 10.0)),
                          "hold_s": draw(f32(0.0, 60.0)),
                          "timeout_s": draw(f32(1.0, 600.0))}},
    }
    return job.from_mapping(mapping)


@settings(max_examples=200, deadline=None)
@given(jobs())
def test_a_job_comes_back_the_same(j: job.JobFile) -> None:
    assert decode(encode(j)) == as_sent(j)


def test_the_example_items() -> None:
    j = job.load(EXAMPLE)
    items = encode(j)
    kinds = [it.command for it in items]
    assert kinds == [JobItem.PIPE, JobItem.KEEP_OUT, JobItem.KEEP_OUT, JobItem.JOB,
                     JobItem.SEGMENT, JobItem.SEGMENT, *[JobItem.STOP] * 4,
                     JobItem.SEGMENT, *[JobItem.STOP] * 3]
    assert math.isnan(items[0].param2)  # no gear height
    assert items[4].z == 20.0 and math.isnan(items[5].z)  # stop_every_deg, then a list
    back = decode(items)
    assert [s.angle_deg for s in job.stops(back.job)] == \
        [s.angle_deg for s in job.stops(j.job)]
    assert back == as_sent(j)
    # 0.16 m is no float32: on the wire it is a little less, within the range only as read
    assert items[0].param1 == float32(0.16) < 0.16 == back.pipe.diameter_m


def example_mapping() -> dict[str, Any]:
    return copy.deepcopy(load_yaml(EXAMPLE))


def example_items() -> list[MissionItem]:
    return list(encode(job.load(EXAMPLE)))


def refusal(fn: Any, *args: Any) -> str:
    with pytest.raises(ConfigError) as info:
        fn(*args)
    return str(info.value)


def test_a_bad_stop_is_refused_by_its_key_as_for_a_file() -> None:
    m = example_mapping()
    m["job"]["segments"][1]["stops_deg"][0] = 100.0
    items = example_items()
    first_stop = next(i for i, it in enumerate(items) if it.command == JobItem.STOP)
    items[first_stop] = dataclasses.replace(items[first_stop], param1=100.0)
    from_items = refusal(decode, items)
    assert from_items == refusal(job.from_mapping, m)
    assert from_items.startswith("job.segments[1].stops_deg[0]: 100 deg is not on")


@pytest.mark.parametrize(("index", "change", "key"), [
    (0, {"param1": 0.5}, "pipe.diameter_m"),
    (1, {"param2": 88.0}, "keep_out[0].to_deg"),  # an empty sector
    (3, {"param4": 1.5}, "job.passes"),  # not an integer
    (3, {"param2": math.nan}, "job.dwell.hold_s"),
    (4, {"param3": 0.0}, "job.segments[0].direction"),
    (5, {"z": 10.0}, "job.segments[1].stop_every_deg"),  # and stops: both
])
def test_bad_values_name_their_key(index: int, change: dict[str, float], key: str) -> None:
    items = example_items()
    items[index] = dataclasses.replace(items[index], **change)
    assert refusal(decode, items).startswith(key + ": ")


def test_a_missing_pipe_is_named() -> None:
    items = [it for it in example_items() if it.command != JobItem.PIPE]
    assert refusal(decode, items).startswith("pipe: ")


@pytest.mark.parametrize(("items", "words"), [
    ([MissionItem(JobItem.STOP, 10.0)], "mission item 0: a STOP before any SEGMENT"),
    ([MissionItem(16)], "mission item 0: command 16 is not a job item (31000-31004)"),
    ([MissionItem(JobItem.PIPE, 0.2, frame=0)], "mission item 0: frame 0"),
    ([MissionItem(JobItem.PIPE, 0.2)] * 2, "mission item 1: a second PIPE"),
    ([MissionItem(JobItem.JOB, 1, 1, 20, 1)] * 2, "mission item 1: a second JOB"),
    ([MissionItem(JobItem.PIPE, 0.2)], "no JOB item"),
])
def test_items_that_are_no_job(items: list[MissionItem], words: str) -> None:
    with pytest.raises(JobTransferError, match=words.replace("(", r"\(").replace(")", r"\)")):
        to_mapping(items)


# --- the sender -----------------------------------------------------------------------------
ITEMS = tuple(encode(job.load(EXAMPLE)))
N = len(ITEMS)
T = MISSION_TIMEOUT_S


def test_sender_happy_path() -> None:
    s = JobSender(ITEMS)
    assert s.start(0.0) == [SendCount(N)]
    for k in range(N):
        assert s.on_request(k, 0.1) == [SendItem(k, ITEMS[k])]
    assert s.outcome is None
    s.on_ack(MissionResult.ACCEPTED, 0.2)
    assert s.outcome is not None and s.outcome.accepted
    assert s.poll(100.0) == [] and s.on_request(0, 100.0) == []


def test_sender_resends_the_count_then_gives_up_naming_the_step() -> None:
    s = JobSender(ITEMS)
    s.start(0.0)
    assert s.poll(T - 0.01) == []
    now = 0.0
    for _ in range(MISSION_RETRIES):
        now += T
        assert s.poll(now) == [SendCount(N)]
    assert s.outcome is None
    assert s.poll(now + T) == []
    assert s.outcome is not None and s.outcome.result is None
    assert s.outcome.error == (f"no MISSION_REQUEST for item 0 (after MISSION_COUNT) after "
                               f"{MISSION_RETRIES + 1} tries, {T:g} s each")


def test_sender_resends_a_lost_item_and_answers_a_repeated_request() -> None:
    s = JobSender(ITEMS)
    s.start(0.0)
    s.on_request(0, 0.0)
    s.on_request(1, 0.1)
    assert s.poll(0.1 + T) == [SendItem(1, ITEMS[1])]
    assert s.on_request(0, 2.0) == [SendItem(0, ITEMS[0])]  # the receiver asks again
    assert s.on_request(N, 2.0) == []  # not an item: ignored
    assert s.waiting_for == "MISSION_REQUEST for item 1"


def test_sender_waits_for_the_ack_after_the_last_item() -> None:
    s = JobSender(ITEMS)
    s.start(0.0)
    for k in range(N):
        s.on_request(k, 0.0)
    now = 0.0
    for _ in range(MISSION_RETRIES + 1):
        now += T
        s.poll(now)
    assert s.outcome is not None
    assert s.outcome.error.startswith("no MISSION_ACK (after the last item) after")


def test_sender_takes_a_refusal_as_the_outcome() -> None:
    s = JobSender(ITEMS)
    s.start(0.0)
    s.on_ack(MissionResult.INVALID, 0.1)
    assert s.outcome is not None and not s.outcome.accepted
    assert s.outcome.result is MissionResult.INVALID
    s2 = JobSender(ITEMS)
    s2.on_ack(99, 0.0)  # not a known result: kept as the number
    assert s2.outcome is not None and s2.outcome.result == 99


# --- the receiver ---------------------------------------------------------------------------
def receive_all(r: JobReceiver, items: tuple[MissionItem, ...], now: float = 0.0
                ) -> list[Any]:
    out = r.on_count(len(items), MAV_MISSION_TYPE_MISSION, now)
    for k, it in enumerate(items):
        assert out == [RequestItem(k)]
        out = r.on_item(k, it, MAV_MISSION_TYPE_MISSION, now)
    return out


def test_receiver_happy_path() -> None:
    r = JobReceiver()
    assert receive_all(r, ITEMS) == [Received(ITEMS)]
    assert not r.receiving
    assert r.answer(MissionResult.ACCEPTED) == [SendAck(MissionResult.ACCEPTED)]
    assert r.poll(100.0) == []


def test_receiver_re_requests_out_of_sequence_and_repeated_items() -> None:
    r = JobReceiver()
    r.on_count(N, MAV_MISSION_TYPE_MISSION, 0.0)
    r.on_item(0, ITEMS[0], MAV_MISSION_TYPE_MISSION, 0.0)
    assert r.on_item(2, ITEMS[2], MAV_MISSION_TYPE_MISSION, 0.1) == [RequestItem(1)]
    assert r.on_item(0, ITEMS[0], MAV_MISSION_TYPE_MISSION, 0.1) == [RequestItem(1)]
    assert r.on_item(1, ITEMS[1], MAV_MISSION_TYPE_MISSION, 0.1) == [RequestItem(2)]


def test_receiver_asks_again_on_timeout_then_cancels() -> None:
    r = JobReceiver()
    r.on_count(N, MAV_MISSION_TYPE_MISSION, 0.0)
    r.on_item(0, ITEMS[0], MAV_MISSION_TYPE_MISSION, 0.0)
    assert r.poll(T - 0.01) == []
    now = 0.0
    for _ in range(MISSION_RETRIES):
        now += T
        assert r.poll(now) == [RequestItem(1)]
    assert r.poll(now + T) == [SendAck(MissionResult.OPERATION_CANCELLED)]
    assert not r.receiving
    assert r.on_item(1, ITEMS[1], MAV_MISSION_TYPE_MISSION, now) == []  # nothing running


def test_a_new_count_restarts_the_transfer() -> None:
    r = JobReceiver()
    r.on_count(N, MAV_MISSION_TYPE_MISSION, 0.0)
    r.on_item(0, ITEMS[0], MAV_MISSION_TYPE_MISSION, 0.0)
    short = ITEMS[:4]
    assert receive_all(r, short) == [Received(short)]


def test_receiver_refuses_other_types_and_too_many_items() -> None:
    r = JobReceiver(max_items=5)
    assert r.on_count(3, FENCE, 0.0) == [SendAck(MissionResult.UNSUPPORTED, FENCE)]
    assert r.on_count(6, MAV_MISSION_TYPE_MISSION, 0.0) == [SendAck(MissionResult.NO_SPACE)]
    assert not r.receiving
    assert r.on_count(0, MAV_MISSION_TYPE_MISSION, 0.0) == [Received(())]
    r.on_count(2, MAV_MISSION_TYPE_MISSION, 0.0)
    assert r.on_item(0, ITEMS[0], FENCE, 0.0) == []  # another type's item is not ours


def test_the_last_item_again_gets_the_same_ack() -> None:
    r = JobReceiver()
    receive_all(r, ITEMS)
    r.answer(MissionResult.INVALID)
    assert r.on_item(N - 1, ITEMS[-1], MAV_MISSION_TYPE_MISSION, 5.0) == \
        [SendAck(MissionResult.INVALID)]
    assert r.on_item(0, ITEMS[0], MAV_MISSION_TYPE_MISSION, 5.0) == []


def test_clear_all_cancels_a_transfer() -> None:
    r = JobReceiver()
    r.on_count(N, MAV_MISSION_TYPE_MISSION, 0.0)
    assert not r.on_clear_all(FENCE) and r.receiving
    assert r.on_clear_all(MAV_MISSION_TYPE_ALL) and not r.receiving
    assert r.on_clear_all(MAV_MISSION_TYPE_MISSION)
    assert r.poll(100.0) == []


# --- both ends over a channel that loses messages -------------------------------------------
def upload(drops: list[bool], step: float = 0.1, limit_s: float = 120.0
           ) -> tuple[JobSender, list[tuple[MissionItem, ...]]]:
    """Sender and receiver wired together; message k is lost when drops[k] (every message
    after the list arrives). The receiver accepts what it receives."""
    sender, receiver = JobSender(ITEMS), JobReceiver()
    loaded: list[tuple[MissionItem, ...]] = []
    lost = iter(drops)
    now = 0.0
    to_receiver: list[Any] = sender.start(now)
    to_sender: list[Any] = []
    while sender.outcome is None and now < limit_s:
        for out in [o for o in to_receiver if not next(lost, False)]:
            if isinstance(out, SendCount):
                to_sender += receiver.on_count(out.count, MAV_MISSION_TYPE_MISSION, now)
            else:
                to_sender += receiver.on_item(out.seq, out.item, MAV_MISSION_TYPE_MISSION, now)
        to_receiver = []
        for out in to_sender:
            if isinstance(out, Received):
                loaded.append(out.items)
                to_sender.extend(receiver.answer(MissionResult.ACCEPTED))
        for out in [o for o in to_sender if not isinstance(o, Received)
                    and not next(lost, False)]:
            if isinstance(out, RequestItem):
                to_receiver += sender.on_request(out.seq, now)
            else:
                sender.on_ack(out.result, now)
        to_sender = []
        now += step
        to_receiver += sender.poll(now)
        to_sender += receiver.poll(now)
    return sender, loaded


@settings(max_examples=150, deadline=None)
@given(st.lists(st.booleans(), max_size=3 * N))
def test_an_upload_survives_up_to_retries_losses(drops: list[bool]) -> None:
    drops = drops if sum(drops) <= MISSION_RETRIES else []
    sender, loaded = upload(drops)
    assert sender.outcome is not None and sender.outcome.accepted
    assert loaded and all(got == ITEMS for got in loaded)


def test_an_upload_with_every_message_lost_names_the_step() -> None:
    sender, loaded = upload([True] * 1000)
    assert loaded == []
    assert sender.outcome is not None and sender.outcome.result is None
    assert "MISSION_REQUEST for item 0" in sender.outcome.error


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_decimal_is_the_same_float32(wire: float) -> None:
    assert float32(decimal(wire)) == wire


def test_decimal_near_float32s_largest() -> None:
    largest = float32(3.4028234663852886e38)
    assert decimal(largest) == 3.4028235e38 and float32(decimal(largest)) == largest
    assert float32(decimal(3.4025001647762064e38)) == 3.4025001647762064e38
