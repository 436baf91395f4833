"""A job's payload trigger as MAVLink commands, and the payload's answers matched back to
the stop. Pure: the shell (node.py) sends the commands it returns, feeds it the answers
and its wall clock.

- camera: MAV_CMD_IMAGE_START_CAPTURE (param3 = 1 image, param4 = the stop's sequence
  number) to the vehicle's camera component (protocol.CAMERA_COMPID); its COMMAND_ACK, then
  its CAMERA_IMAGE_CAPTURED (image_index) is the answer.
- relay / servo: MAV_CMD_DO_SET_RELAY / MAV_CMD_DO_SET_SERVO to the autopilot; its
  COMMAND_ACK is the answer. A relay with `pulse_s` is switched off again after it.

As the MAVLink command protocol has it, a command without its COMMAND_ACK is sent again
every `retry_s`, at most `retries` times, its confirmation field counting up;
MAV_RESULT_IN_PROGRESS stops the resends. One trigger is outstanding at a time (the job
waits for each stop's answer): a new one replaces it, and answers for no outstanding stop
are dropped. The job, not this module, gives up on a payload that never answers
(job_runner: `payload_timeout_s`, recorded as "no answer").
"""

from __future__ import annotations

from dataclasses import dataclass

from ..protocol import (
    AUTOPILOT_COMPID,
    CAMERA_COMPID,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_DO_SET_SERVO,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
)
from .settings import PayloadSettings


@dataclass(frozen=True, slots=True)
class PayloadCommand:
    """One COMMAND_LONG to send to (the vehicle's sysid, `component`)."""

    component: int
    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirmation: int = 0


@dataclass(frozen=True, slots=True)
class PayloadAnswer:
    stop: int
    text: str  # the stop record's payload column, e.g. "camera image 3"


@dataclass(slots=True)
class _Pending:
    stop: int
    command: PayloadCommand
    sent_at: float
    sends: int = 1
    acked: bool = False  # resends stop (ACCEPTED for the camera, or IN_PROGRESS)


class PayloadTrigger:
    """The outstanding trigger and the relay's switch-off."""

    def __init__(self, settings: PayloadSettings) -> None:
        self.s = settings
        self._pending: _Pending | None = None
        self._relay_off_at: float | None = None

    def _command(self) -> tuple[PayloadCommand, str]:
        s = self.s
        if s.kind == "camera":
            return PayloadCommand(CAMERA_COMPID, MAV_CMD_IMAGE_START_CAPTURE,
                                  (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)), "camera"
        if s.kind == "relay":
            return PayloadCommand(AUTOPILOT_COMPID, MAV_CMD_DO_SET_RELAY,
                                  (float(s.relay), 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)), "relay"
        return PayloadCommand(AUTOPILOT_COMPID, MAV_CMD_DO_SET_SERVO,
                              (float(s.servo), float(s.pwm), 0.0, 0.0, 0.0, 0.0, 0.0)), "servo"

    def trigger(self, stop: int, sequence: int, now: float) -> PayloadCommand:
        """The command that triggers the payload for `stop` (send it now)."""
        command, _ = self._command()
        if command.command == MAV_CMD_IMAGE_START_CAPTURE:
            p = command.params
            command = PayloadCommand(command.component, command.command,
                                     (p[0], p[1], p[2], float(sequence), p[4], p[5], p[6]))
        self._pending = _Pending(stop, command, now)
        return command

    def due(self, now: float) -> list[PayloadCommand]:
        """Resends that are due, and the relay's switch-off."""
        out: list[PayloadCommand] = []
        p = self._pending
        if p is not None and not p.acked and p.sends <= self.s.retries \
                and now - p.sent_at >= self.s.retry_s:
            p.command = PayloadCommand(p.command.component, p.command.command,
                                       p.command.params, min(p.sends, 255))
            p.sends += 1
            p.sent_at = now
            out.append(p.command)
        if self._relay_off_at is not None and now >= self._relay_off_at:
            self._relay_off_at = None
            out.append(PayloadCommand(AUTOPILOT_COMPID, MAV_CMD_DO_SET_RELAY,
                                      (float(self.s.relay), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
        return out

    def ack(self, command: int, result: int, component: int, now: float
            ) -> PayloadAnswer | None:
        """A COMMAND_ACK from `component`: the answer for a relay or servo (or a camera's
        refusal); a camera's ACCEPTED only stops the resends."""
        p = self._pending
        if p is None or command != p.command.command or component != p.command.component:
            return None
        if result == MAV_RESULT_IN_PROGRESS:
            p.acked = True
            return None
        _, kind = self._command()
        if result != MAV_RESULT_ACCEPTED:
            self._pending = None
            return PayloadAnswer(p.stop, f"{kind} refused (result {result})")
        if kind == "camera":
            p.acked = True  # the image follows in CAMERA_IMAGE_CAPTURED
            return None
        self._pending = None
        if kind == "relay":
            if self.s.pulse_s > 0.0:
                self._relay_off_at = now + self.s.pulse_s
            return PayloadAnswer(p.stop, f"relay {self.s.relay} on")
        return PayloadAnswer(p.stop, f"servo {self.s.servo} at {self.s.pwm} us")

    def captured(self, image_index: int, capture_result: int, component: int
                 ) -> PayloadAnswer | None:
        """CAMERA_IMAGE_CAPTURED from `component`: the camera's answer."""
        p = self._pending
        if p is None or component != CAMERA_COMPID \
                or p.command.command != MAV_CMD_IMAGE_START_CAPTURE:
            return None
        self._pending = None
        failed = "" if capture_result == 1 else " failed"
        return PayloadAnswer(p.stop, f"camera image {image_index}{failed}")
