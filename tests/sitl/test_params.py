"""The parameter protocol in the SITL vehicle (issue 12, item 5): the patch's and the
frame's parameters over PARAM_REQUEST_LIST / READ / SET / VALUE on real loopback sockets,
with the patch's rules (types, INSP_TMO_MS clamped on use, MOT_BIDIR latched at boot), and
the vehicle using what was set."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from sitl_rig import Peer, Rig

from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    ARM_DISARM_FORCE,
    COMPANION_COMPID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    TEXT_STREAM_LOST,
    CopterMode,
)
from sitl import params


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig(gcs_peers=2)
    yield r
    r.close()


def values_of(peer: Peer) -> dict[str, Any]:
    return {m.param_id: m for m in peer.of_type("PARAM_VALUE")}


def param_set(peer: Peer, name: str, value: float, ptype: int = params.REAL32) -> None:
    peer.send(peer.mav.param_set_encode(1, 1, name.encode(), value, ptype))


def arm(rig: Rig, peer: Peer, force: bool = False) -> int:
    before = len(peer.of_type("COMMAND_ACK"))
    peer.send(peer.mav.command_long_encode(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                           ARM_DISARM_FORCE if force else 0, 0, 0, 0, 0, 0))
    rig.settle(20)
    return int(peer.of_type("COMMAND_ACK")[before].result)


# --- the store ------------------------------------------------------------------------------
def test_every_parameter_of_the_frame_file_is_there_with_its_value() -> None:
    frame = params.read_parm(params.FRAME_FILE.read_text(), "bimppi.parm")
    from sitl.config import AutopilotConfig

    store = params.ParamStore.boot_with_frame_file(AutopilotConfig())
    for name, value in frame.items():
        assert store.get(name) == pytest.approx(value), name
    for spec in params.PATCH_PARAMS:
        assert spec.name in store.names
    assert store.get("MOT_BIDIR") == 1 and store.get("INSP_CMP_COMPID") == COMPANION_COMPID


def test_a_frame_file_with_an_untyped_name_is_refused() -> None:
    from sitl.config import AutopilotConfig

    with pytest.raises(params.ParamFileError, match="no known type: NOPE_PARAM"):
        params.ParamStore.boot(AutopilotConfig(), {"NOPE_PARAM": 1.0})
    with pytest.raises(params.ParamFileError, match="f:2: expected NAME VALUE"):
        params.read_parm("A 1\nB 2 3\n", "f")


@given(st.sampled_from([params.INT8, params.INT16, params.INT32]), st.floats(-1e10, 1e10))
def test_integer_parameters_store_as_the_firmware(ptype: int, value: float) -> None:
    lo, hi = params.TYPE_LIMITS[ptype]
    stored = params.stored_value(ptype, value)
    assert stored == int(stored) and lo <= stored <= hi
    if lo + 1 <= value <= hi - 1:
        assert abs(stored - value) < 1.0
        assert stored == math.trunc(value + math.copysign(0.01, value))


@given(st.integers(-32768, 32767))
def test_the_timeout_in_use_is_always_in_the_patch_range(stored: int) -> None:
    assert 20 <= params.effective_timeout_ms(stored) <= 1000


# --- the protocol on sockets ----------------------------------------------------------------
def test_list_read_by_name_and_by_index(rig: Rig) -> None:
    a, _b = rig.gcs
    a.send(a.mav.param_request_list_encode(1, 1))
    rig.settle(20)
    got = a.of_type("PARAM_VALUE")
    n = len(rig.server.params)
    assert len(got) == n and {m.param_count for m in got} == {n}
    assert sorted(m.param_index for m in got) == list(range(n))
    by_name = {m.param_id: m for m in got}
    assert by_name["INSP_TMO_MS"].param_value == 100
    assert by_name["INSP_TMO_MS"].param_type == params.INT16
    assert by_name["INSP_PUSH"].param_value == pytest.approx(0.65)
    assert by_name["SERVO3_FUNCTION"].param_value == 35
    a.seen.clear()
    a.send(a.mav.param_request_read_encode(1, 1, b"MOT_BIDIR", -1))
    a.send(a.mav.param_request_read_encode(1, 1, b"", by_name["FLTMODE6"].param_index))
    a.send(a.mav.param_request_read_encode(1, 1, b"NO_SUCH", -1))
    rig.settle(20)
    assert [(m.param_id, m.param_value) for m in a.of_type("PARAM_VALUE")] == \
        [("MOT_BIDIR", 1), ("FLTMODE6", 50)]


def test_a_set_is_answered_to_every_ground_station_and_changes_the_hold_timeout(
        rig: Rig) -> None:
    a, b = rig.gcs
    param_set(a, "INSP_TMO_MS", 300, params.INT16)
    rig.settle(20)
    for peer in (a, b):
        assert values_of(peer)["INSP_TMO_MS"].param_value == 300
    assert hold_after_ms(rig) == pytest.approx(300, abs=6)


def test_an_out_of_range_timeout_is_stored_but_used_clamped(rig: Rig) -> None:
    a, _b = rig.gcs
    param_set(a, "INSP_TMO_MS", 5000, params.INT16)
    param_set(a, "INSP_LOG", 300, params.INT8)  # beyond its type: clamped to it
    rig.settle(20)
    assert values_of(a)["INSP_TMO_MS"].param_value == 5000  # as the firmware reports it
    assert values_of(a)["INSP_LOG"].param_value == 127
    assert rig.vehicle.autopilot.stream.timeout_us == 1_000_000


def test_unknown_and_non_finite_sets_change_nothing(rig: Rig) -> None:
    a, _b = rig.gcs
    param_set(a, "NO_SUCH", 1)
    param_set(a, "INSP_PUSH", math.nan)
    rig.settle(20)
    assert not a.of_type("PARAM_VALUE")
    assert rig.server.params.get("INSP_PUSH") == pytest.approx(0.65)


def test_companion_and_push_take_effect(rig: Rig) -> None:
    a, _b = rig.gcs
    param_set(a, "INSP_CMP_COMPID", 42, params.INT16)
    param_set(a, "INSP_CMP_SYSID", 7, params.INT16)
    param_set(a, "INSP_PUSH", 0.8)
    rig.settle(20)
    ap = rig.vehicle.autopilot
    assert ap.stream.companion == (7, 42)
    assert ap.cfg.insp_push == pytest.approx(0.8)


def test_mot_bidir_is_latched_at_boot_and_checked_at_arming(rig: Rig) -> None:
    a, _b = rig.gcs
    param_set(a, "MOT_BIDIR", 0, params.INT8)
    rig.settle(20)
    assert values_of(a)["MOT_BIDIR"].param_value == 0  # stored, as the firmware does
    assert arm(rig, a) == MAV_RESULT_FAILED
    texts = [m.text for m in a.of_type("STATUSTEXT")]
    assert "PreArm: MOT_BIDIR changed, reboot required" in texts
    param_set(a, "MOT_BIDIR", 1, params.INT8)
    rig.settle(20)
    assert arm(rig, a) == MAV_RESULT_ACCEPTED and rig.vehicle.autopilot.armed


def test_forced_arming_skips_the_check(rig: Rig) -> None:
    a, _b = rig.gcs
    param_set(a, "MOT_BIDIR", 0, params.INT8)
    rig.settle(20)
    assert arm(rig, a, force=True) == MAV_RESULT_ACCEPTED


# --- HOLD timing on the vehicle -------------------------------------------------------------
def hold_after_ms(rig: Rig) -> float:
    """Arm, stream frames as the companion, enter INSPECT, stop streaming: the simulated
    time from the last frame to the vehicle's `stream lost` text."""
    port = rig.links[0].sock.getsockname()[1]
    companion = Peer(port, 1, COMPANION_COMPID)
    try:
        ap = rig.vehicle.autopilot
        a = rig.gcs[0]
        assert arm(rig, a) == MAV_RESULT_ACCEPTED
        t0 = rig.vehicle.t_us
        for i in range(40):
            companion.send(companion.mav.set_actuator_control_target_encode(
                t0 + i * 2000, ACTUATOR_GROUP, 1, 1, [-0.3] * 4 + [0.0] * 4))
            rig.server.poll(0.01)
            rig.server.step()
            if i == 30:
                assert ap.set_mode(int(CopterMode.INSPECT), rig.vehicle.t_us)[0] == \
                    MAV_RESULT_ACCEPTED
        last = ap.stream.last_valid_us
        assert last is not None
        for _ in range(2000):
            rig.server.step()
            if any(m.text.startswith(TEXT_STREAM_LOST) for m in a.of_type("STATUSTEXT")):
                return (rig.vehicle.t_us - last) / 1000
        raise AssertionError("no HOLD")
    finally:
        companion.close()


def test_the_default_timeout_holds_after_100_ms(rig: Rig) -> None:
    assert hold_after_ms(rig) == pytest.approx(100, abs=6)


def test_a_bad_frame_file_stops_the_sitl_with_its_name(tmp_path: Any, monkeypatch: Any,
                                                       capsys: Any) -> None:
    from sitl import cli

    bad = tmp_path / "frame.parm"
    bad.write_text("FRAME_CLASS 1\nBOGUS_PARAM 3\n")
    monkeypatch.setattr(params, "FRAME_FILE", bad)
    assert cli.main(["--companion", f"udpin:127.0.0.1:{free_udp_port()}", "--gcs", "none",
                     "--duration", "0.01", "--quiet"]) == 2
    assert "parameters with no known type: BOGUS_PARAM" in capsys.readouterr().err
