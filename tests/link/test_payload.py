"""The payload trigger as MAVLink commands: what is sent for each kind, the command
protocol's resends, and the answers matched back to the stop."""

from __future__ import annotations

from bimppi_link.link.payload import PayloadAnswer, PayloadTrigger
from bimppi_link.link.settings import PayloadSettings
from bimppi_link.protocol import (
    AUTOPILOT_COMPID,
    CAMERA_COMPID,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_DO_SET_SERVO,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_IN_PROGRESS,
)


def test_a_camera_trigger_captures_one_image_with_the_sequence_and_answers_with_its_index(
) -> None:
    p = PayloadTrigger(PayloadSettings())
    c = p.trigger(3, 4, 0.0)
    assert (c.component, c.command, c.params[2], c.params[3], c.confirmation) == \
        (CAMERA_COMPID, MAV_CMD_IMAGE_START_CAPTURE, 1.0, 4.0, 0)
    # the autopilot's ACK for another command, or from another component: not the camera's
    assert p.ack(MAV_CMD_IMAGE_START_CAPTURE, MAV_RESULT_ACCEPTED, AUTOPILOT_COMPID, 0.1) is None
    assert p.ack(MAV_CMD_IMAGE_START_CAPTURE, MAV_RESULT_ACCEPTED, CAMERA_COMPID, 0.1) is None
    assert p.due(5.0) == []  # acked: no resend
    assert p.captured(7, 1, CAMERA_COMPID) == PayloadAnswer(3, "camera image 7")
    assert p.captured(8, 1, CAMERA_COMPID) is None  # nothing outstanding any more


def test_without_an_ack_the_command_is_resent_with_its_confirmation_counting_up() -> None:
    p = PayloadTrigger(PayloadSettings(retry_s=1.0, retries=2))
    p.trigger(0, 1, 0.0)
    assert p.due(0.5) == []
    sent = [c.confirmation for now in (1.0, 1.5, 2.0, 3.0, 9.0) for c in p.due(now)]
    assert sent == [1, 2]  # then no more: the job records "no answer" after its timeout
    q = PayloadTrigger(PayloadSettings(retry_s=1.0, retries=2))
    q.trigger(0, 1, 0.0)
    assert q.ack(MAV_CMD_IMAGE_START_CAPTURE, MAV_RESULT_IN_PROGRESS, CAMERA_COMPID, 0.2) is None
    assert q.due(5.0) == []  # in progress: no resend


def test_a_refusal_is_the_answer_and_a_failed_capture_says_so() -> None:
    p = PayloadTrigger(PayloadSettings())
    p.trigger(2, 3, 0.0)
    assert p.ack(MAV_CMD_IMAGE_START_CAPTURE, MAV_RESULT_DENIED, CAMERA_COMPID, 0.1) == \
        PayloadAnswer(2, f"camera refused (result {MAV_RESULT_DENIED})")
    p.trigger(4, 5, 1.0)
    assert p.captured(0, 0, CAMERA_COMPID) == PayloadAnswer(4, "camera image 0 failed")


def test_a_relay_is_set_through_the_autopilot_and_switched_off_after_its_pulse() -> None:
    p = PayloadTrigger(PayloadSettings(kind="relay", relay=2, pulse_s=0.5))
    c = p.trigger(1, 2, 0.0)
    assert (c.component, c.command, c.params[:2]) == (AUTOPILOT_COMPID, MAV_CMD_DO_SET_RELAY,
                                                      (2.0, 1.0))
    assert p.ack(MAV_CMD_DO_SET_RELAY, MAV_RESULT_ACCEPTED, AUTOPILOT_COMPID, 1.0) == \
        PayloadAnswer(1, "relay 2 on")
    assert p.due(1.4) == []
    off = p.due(1.5)
    assert [(c.command, c.params[:2]) for c in off] == [(MAV_CMD_DO_SET_RELAY, (2.0, 0.0))]
    assert p.due(9.0) == []


def test_a_servo_is_set_to_its_pulse_through_the_autopilot() -> None:
    p = PayloadTrigger(PayloadSettings(kind="servo", servo=10, pwm=1700))
    c = p.trigger(5, 6, 0.0)
    assert (c.component, c.command, c.params[:2]) == (AUTOPILOT_COMPID, MAV_CMD_DO_SET_SERVO,
                                                      (10.0, 1700.0))
    assert p.ack(MAV_CMD_DO_SET_SERVO, MAV_RESULT_ACCEPTED, AUTOPILOT_COMPID, 0.1) == \
        PayloadAnswer(5, "servo 10 at 1700 us")
