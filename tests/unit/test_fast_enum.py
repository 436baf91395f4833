"""IdentityEnum (bimppi_link/fast_enum.py): the per-sample enums hash in C, by identity,
and still behave as Enums (lookup by value, sets and dicts, pickling)."""

from __future__ import annotations

import pickle

import pytest

from bimppi_link.angle import Verdict
from bimppi_link.fast_enum import IdentityEnum
from bimppi_link.modes import STREAMING_STATES, SUPERVISED_STATES, Input, State


@pytest.mark.parametrize("cls", [Verdict, State, Input])
def test_the_per_sample_enums_hash_by_identity_in_c(cls: type[IdentityEnum]) -> None:
    assert issubclass(cls, IdentityEnum)
    assert cls.__hash__ is object.__hash__  # not Enum's Python-level hash of the name
    for member in cls:
        assert hash(member) == object.__hash__(member)
        assert cls(member.value) is member
        assert pickle.loads(pickle.dumps(member)) is member
        assert {member: 1}[pickle.loads(pickle.dumps(member))] == 1


def test_state_sets_answer_as_before() -> None:
    assert State.I in STREAMING_STATES and State.I in SUPERVISED_STATES
    assert State.N not in STREAMING_STATES and State.ENTER not in SUPERVISED_STATES
    assert Verdict.ACCEPTED.usable and not Verdict.GLITCH.usable
