"""The loop's send: a shell that passes one gets the frame the moment it is made, before
the sample's bookkeeping (the load estimator's update, the delay estimator's record, the
supervisor), so the frame's latency carries none of it; and sending from inside the loop
changes nothing the loop decides."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, given, settings

from bimppi_link.adaptation import Adaptation
from bimppi_link.delay import LoopDelayEstimator
from bimppi_link.inspection_loop import AttitudeSample, Frame, InspectionLoop
from bimppi_link.protocol import MAV_CMD_PLAN_START
from bimppi_link.supervisor import Supervisor

from .test_inspection_loop import INPUTS, Vehicle, new_loop
from .test_loop_adaptation import World, adapted_loop, perturbed

BOOKKEEPING = ((Adaptation, "update"), (LoopDelayEstimator, "frame_sent"),
               (Supervisor, "sample"))


@pytest.fixture
def calls(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The names of the bookkeeping calls, in the order the loop makes them."""
    order: list[str] = []
    for cls, name in BOOKKEEPING:
        real = getattr(cls, name)

        def spy(self: object, *args: object, _real: Callable[..., object] = real,
                _name: str = f"{cls.__name__}.{name}") -> object:
            order.append(_name)
            return _real(self, *args)

        monkeypatch.setattr(cls, name, spy)
    return order


def flying_adaptive() -> World:
    """An adaptive loop in I on the perturbed vehicle (every bookkeeping call is made)."""
    loop, _ = adapted_loop()
    world = World(loop, perturbed())
    world.enter_i()
    return world


def test_the_frame_leaves_before_the_samples_bookkeeping(calls: list[str]) -> None:
    world = flying_adaptive()
    sent: list[Frame] = []

    def send(frame: Frame) -> None:
        calls.append("send")
        sent.append(frame)

    world.send = send
    calls.clear()
    world.sample()
    assert calls == ["send", "Adaptation.update", "LoopDelayEstimator.frame_sent",
                     "Supervisor.sample"]
    assert sent == world.frames[-1:]  # the step's frame, once


def test_a_send_that_raises_still_books_the_sample(calls: list[str]) -> None:
    world = flying_adaptive()

    def broken(_frame: Frame) -> None:
        raise OSError("the socket is gone")

    world.send = broken
    calls.clear()
    with pytest.raises(OSError, match="the socket is gone"):
        world.sample()
    assert calls == ["Adaptation.update", "LoopDelayEstimator.frame_sent",
                     "Supervisor.sample"]
    world.send = None
    before = world.frames[-1].time_usec
    world.frames.clear()
    world.sample(5)  # the loop goes on: its frames still named increasingly
    names = [before, *(f.time_usec for f in world.frames)]
    assert names == sorted(set(names)) and len(names) == 6


def test_sending_from_the_loop_flies_the_same_frames() -> None:
    """Two adaptive loops on the same perturbed vehicle, into I and 10 s into a plan, one
    sending from inside the loop: the same frames, bit for bit, and the same estimate."""
    quiet, sending = flying_adaptive(), flying_adaptive()
    sent: list[Frame] = []
    sending.send = sent.append
    for world in (quiet, sending):
        world.frames.clear()
        decision, _ = world.loop.command(MAV_CMD_PLAN_START, 0, 6.0, 1, fresh=True)
        assert decision is not None and decision.accepted, decision
        world.sample(2000)
    assert len(quiet.frames) == 2000
    assert sending.frames == quiet.frames and sent == quiet.frames
    assert quiet.loop.adaptation is not None and sending.loop.adaptation is not None
    assert repr(sending.loop.adaptation.estimate) == repr(quiet.loop.adaptation.estimate)


def _transcript(loop: InspectionLoop, inputs: list[tuple], boot_ms: int, usec: int,  # type: ignore[type-arg]
                send: Callable[[Frame], object] | None) -> tuple[list[str], list[Frame]]:
    """What the loop answers to `inputs`, each answer as text (NaN equals NaN there), and
    the frames of its steps."""
    said: list[str] = []
    frames: list[Frame] = []
    last = 0
    for kind, a, b, c in inputs:
        if kind == "sample" or kind == "nan":
            boot_ms += a if kind == "sample" else 5
            usec += 1
            step = loop.attitude(AttitudeSample(max(boot_ms, 0), b, c, usec), send)
            if step.frame is not None:
                last = step.frame.time_usec
                frames.append(step.frame)
            said.append(repr(step))
        elif kind == "heartbeat":
            said.append(repr(loop.heartbeat(a, b)))
        elif kind == "command":
            said.append(repr(loop.command(a, b, b, c, fresh=True)))
        elif kind == "echo":
            said.append(repr(loop.echo(last, [b, b, b, b, 2.0, 0, 0, 3.0], int(a))))
        elif kind == "text":
            said.append(repr(loop.autopilot_text(a)))
        else:
            said.append(repr(loop.link_lost()))
    return said, frames


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(INPUTS)
def test_a_loop_that_sends_answers_every_input_as_one_that_does_not(
        inputs: list[tuple]) -> None:  # type: ignore[type-arg]
    """From I, whatever arrives: the same steps, events and decisions, and what was sent is
    the steps' frames, each once."""
    vehicles = [Vehicle(new_loop()) for _ in range(2)]
    for vehicle in vehicles:
        vehicle.enter_i()
    quiet, _ = _transcript(vehicles[0].loop, inputs, vehicles[0].boot_ms, vehicles[0].usec,
                           None)
    sent: list[Frame] = []
    sending, frames = _transcript(vehicles[1].loop, inputs, vehicles[1].boot_ms,
                                  vehicles[1].usec, sent.append)
    assert sending == quiet
    assert [repr(f) for f in sent] == [repr(f) for f in frames]
