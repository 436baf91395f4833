"""IdentityEnum: an Enum whose members hash by identity, in C.

Enum's own __hash__ is Python code (the hash of the member's name), and the per-sample path
looks its verdicts and states up in sets and dicts several times a sample (the usable
verdicts, the supervised and streaming states, the transition table). Members are
singletons that Enum compares by identity, so an identity hash agrees with equality.
"""

from __future__ import annotations

from enum import Enum


class IdentityEnum(Enum):
    """An Enum for values looked up on the per-sample path."""

    __hash__ = object.__hash__
