"""The node's small shell parts without sockets: the command gate and the statistics."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from bimppi_link.accounting import InputCounts
from bimppi_link.job_runner import progress
from bimppi_link.link.command_gate import CommandGate, addressed_to_us, command_name
from bimppi_link.link.loop_stats import LoopStats, companion_values
from bimppi_link.protocol import (
    COMPANION_COMPID,
    COMPANION_VALUE_PREFIX,
    MAV_CMD_JOB_CONTROL,
    MAV_CMD_JOB_START,
    MAV_CMD_PLAN_GOTO,
    CompanionValue,
)

GCS_LINK, AP_LINK = object(), object()


class Signer:
    def reason(self, _msg: object) -> str:
        return "bad signature"


def command(signed: bool = False, flagged: bool = False) -> SimpleNamespace:
    """A COMMAND_LONG as the signature check leaves it: `_signed` when it passed, the
    header's signed flag when it carried a signature at all."""
    flags = mavlink.MAVLINK_IFLAG_SIGNED if flagged or signed else 0
    return SimpleNamespace(_signed=signed, _header=SimpleNamespace(incompat_flags=flags))


def test_addressing_and_names() -> None:
    ours = SimpleNamespace(target_system=7, target_component=COMPANION_COMPID)
    assert addressed_to_us(ours, 7)
    assert not addressed_to_us(ours, None) and not addressed_to_us(ours, 8)
    assert not addressed_to_us(SimpleNamespace(target_system=7, target_component=1), 7)
    assert command_name(MAV_CMD_PLAN_GOTO) == "PLAN_GOTO" and command_name(5) == "command 5"
    assert (command_name(MAV_CMD_JOB_START), command_name(MAV_CMD_JOB_CONTROL)) == \
        ("JOB_START", "JOB_CONTROL")


def test_without_signing_only_the_gcs_sysid_commands() -> None:
    gate = CommandGate(255, GCS_LINK, None)
    assert gate.refusal(command(), GCS_LINK, 255) is None
    assert gate.refusal(command(), AP_LINK, 255) is None  # no signed link to insist on
    assert gate.refusal(command(), GCS_LINK, 42) == "sysid: 42 is not the GCS (255)"


def test_with_signing_only_signed_commands_on_the_signed_link() -> None:
    gate = CommandGate(255, GCS_LINK, Signer())  # type: ignore[arg-type]
    assert gate.refusal(command(signed=True), GCS_LINK, 255) is None
    assert gate.refusal(command(signed=True), AP_LINK, 255) == \
        "signing: commands are accepted only on the signed GCS link"
    assert gate.refusal(command(), GCS_LINK, 255) == \
        "signing: unsigned command (signing is required)"
    assert gate.refusal(command(flagged=True), GCS_LINK, 255) == "signing: bad signature"
    assert gate.refusal(command(signed=True), GCS_LINK, 42) == "sysid: 42 is not the GCS (255)"


def test_the_period_and_its_values() -> None:
    s = LoopStats()
    s.samples, s.frames_total, s.missed_total = 200, 1234, 3
    s.answered(40.0, 0.2)
    s.answered(60.0, 0.4)
    period = s.period(2.0)
    assert (period.rate, period.age_mean, period.compute_mean) == pytest.approx((100.0, 0.3,
                                                                                 50.0))
    values = dict(companion_values(s, period, 0.012, InputCounts(), 9))
    assert values[CompanionValue.RATE] == 100.0 and values[CompanionValue.COMPUTE_MAX] == 60.0
    assert values[CompanionValue.DELAY] == 12.0 and values[CompanionValue.FRAMES] == 1234.0
    assert values[CompanionValue.TEXTS_SUPPRESSED] == 9.0
    assert COMPANION_VALUE_PREFIX + "DRP" in values
    jobs = {CompanionValue.JOB_STATE, CompanionValue.JOB_DONE, CompanionValue.JOB_STOPS,
            CompanionValue.JOB_COVERED}  # the job's, job_runner.progress
    assert set(CompanionValue) - {CompanionValue.REF, CompanionValue.PHI,
                                  CompanionValue.TAU} - jobs <= set(values)
    assert {name for name, _ in progress(None, 0.0)} == jobs
    assert companion_values(s, period, None, InputCounts(), 0)[8] == (CompanionValue.DELAY, 0.0)
    s.reset_period()
    assert s.period(1.0).compute_mean == 0.0 and s.frames_total == 1234


def test_link_watch_up_lost_and_silent_streams() -> None:
    from bimppi_link.link.link_watch import LinkWatch

    w = LinkWatch(timeout_s=3.0, check_s=2.0, stream_ids=(30, 65))
    assert w.lost(100.0) is None and not w.up  # never up: nothing to lose
    assert w.heartbeat(10.0) == (True, None) and w.up
    assert w.heartbeat(11.0) == (False, 1.0)
    w.requested((30, 65), 11.0, forget_seen=True)
    w.seen(30, 12.0)
    assert w.silent(12.5) == ()  # both just asked for
    assert w.silent(13.1) == (65,)  # 30 arrives, 65 does not
    w.heard(13.0)  # an ATTITUDE keeps the link up between HEARTBEATs
    assert w.lost(15.5) is None
    assert w.lost(16.5) == 3.5 and not w.up
    assert w.heartbeat(30.0) == (True, 19.0)  # back after the outage: ask again
