"""STATUSTEXT out of both ends (companion and SITL autopilot): a rate limit per kind, and
long texts as MAVLink 2 chunks. Pure: the callers own the clock and the sockets.

Why a limit: every refused command is answered with a text, so a command flood made the
SITL send 143 texts a second (on every link) and the companion 5,380 texts for 2,817
hostile commands in 7 s. The rule (docs/contract.md): texts of one kind (the text up to
its second `: `, digits ignored) at most KIND_BURST at once then KIND_PER_S a second; all
kinds together at most TOTAL_BURST then TOTAL_PER_S. The next text of a kind that had
texts suppressed ends with ` (+N suppressed)`.

Why chunks: a STATUSTEXT carries 50 bytes. A longer text is sent as several, sharing a
non-zero `id`, counting up in `chunk_seq`; the last is shorter than 50 bytes (an empty one
follows a full last chunk). `bimppi gcs` and the MAVProxy module reassemble them
(gcs/commands.TextAssembler).
"""

from __future__ import annotations

import re
from collections import OrderedDict, deque

STATUSTEXT_LEN = 50
MAX_TEXT_BYTES = 50 * 20  # longer texts are cut here (20 chunks)
KIND_BURST = 10
KIND_PER_S = 2.0
TOTAL_BURST = 40
TOTAL_PER_S = 20.0
MAX_KINDS = 64  # kinds remembered; the least recently seen is forgotten

_DIGITS = re.compile(r"[-+]?\d[\d.eE+-]*")


def text_kind(text: str) -> str:
    """What counts as the same text: its first two `: `-separated parts, digits ignored
    (`SET_MODE refused: signing: bad signature` -> `SET_MODE refused: signing`)."""
    head = ": ".join(text.split(": ", 2)[:2])
    return _DIGITS.sub("#", head)[:80]


class _Bucket:
    __slots__ = ("at", "suppressed", "tokens")

    def __init__(self, tokens: float, at: float) -> None:
        self.tokens = tokens
        self.at = at
        self.suppressed = 0

    def take(self, now: float, burst: float, per_s: float) -> bool:
        if now > self.at:
            self.tokens = min(burst, self.tokens + (now - self.at) * per_s)
        self.at = max(self.at, now)
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class TextLimiter:
    """Token buckets per kind and overall; `admit` says whether a text may go now."""

    def __init__(self, kind_burst: int = KIND_BURST, kind_per_s: float = KIND_PER_S,
                 total_burst: int = TOTAL_BURST, total_per_s: float = TOTAL_PER_S,
                 exempt: tuple[str, ...] = ()) -> None:
        self.exempt = exempt  # prefixes of texts peers act on (never suppressed)
        self.kind_burst, self.kind_per_s = kind_burst, kind_per_s
        self.total_burst, self.total_per_s = total_burst, total_per_s
        self._total = _Bucket(total_burst, 0.0)
        self._kinds: OrderedDict[str, _Bucket] = OrderedDict()
        self.sent = 0
        self.suppressed = 0

    def admit(self, text: str, now: float) -> str | None:
        """The text to send now (with the suppressed count of its kind), or None."""
        if self.exempt and text.startswith(self.exempt):
            self.sent += 1
            return text
        kind = text_kind(text)
        bucket = self._kinds.get(kind)
        if bucket is None:
            bucket = self._kinds[kind] = _Bucket(self.kind_burst, now)
            while len(self._kinds) > MAX_KINDS:
                self._kinds.popitem(last=False)
        else:
            self._kinds.move_to_end(kind)
        # The kind first: a flood of one kind must not spend the budget of the others.
        if not bucket.take(now, self.kind_burst, self.kind_per_s) \
                or not self._total.take(now, self.total_burst, self.total_per_s):
            bucket.suppressed += 1
            self.suppressed += 1
            return None
        self.sent += 1
        if bucket.suppressed:
            text = f"{text} (+{bucket.suppressed} suppressed)"
            bucket.suppressed = 0
        return text


def chunks(text: str, text_id: int) -> list[tuple[bytes, int, int]]:
    """(chunk, id, chunk_seq) of the STATUSTEXTs that carry `text`. ASCII only (a UTF-8
    character split across two chunks could not be decoded), cut at MAX_TEXT_BYTES."""
    data = text.encode("ascii", "replace")[:MAX_TEXT_BYTES]
    if len(data) <= STATUSTEXT_LEN:
        return [(data, 0, 0)]
    parts = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
    if len(parts[-1]) == STATUSTEXT_LEN:
        parts.append(b"")  # a full last chunk needs an empty one to end the text
    return [(part, text_id, seq) for seq, part in enumerate(parts)]


def next_text_id(previous: int) -> int:
    """Text ids 1..65535, then around again (0 means "not chunked")."""
    return previous % 65535 + 1


BACKLOG_TEXTS = 20  # texts kept for a link nobody listens on yet
BACKLOG_AGE_S = 60.0  # older than this when someone listens: no longer news


class Backlog:
    """The texts said while a link reached nobody (a udpin GCS link before its ground
    station's first message, a tcpin link before a client), to say once somebody listens.

    Why: a companion restarted mid-job says "resumed in INSPECT" within a second of
    starting, before a ground station beaconing at 1 Hz has been heard, and that text
    was lost. Kept: the last BACKLOG_TEXTS; given back: those at most BACKLOG_AGE_S old,
    with how many were left out.

    >>> b = Backlog()
    >>> b.keep(6, "resumed in INSPECT", now=10.0)
    >>> b.keep(4, "attitude stale", now=75.0)
    >>> b.take(now=80.0)
    ([(4, 'attitude stale')], 1)
    >>> b.take(now=80.0)
    ([], 0)
    """

    def __init__(self, size: int = BACKLOG_TEXTS, max_age_s: float = BACKLOG_AGE_S) -> None:
        self._texts: deque[tuple[float, int, str]] = deque(maxlen=size)
        self._max_age_s = max_age_s
        self._dropped = 0

    def __len__(self) -> int:
        return len(self._texts)

    def keep(self, severity: int, text: str, now: float) -> None:
        if len(self._texts) == self._texts.maxlen:
            self._dropped += 1
        self._texts.append((now, severity, text))

    def take(self, now: float) -> tuple[list[tuple[int, str]], int]:
        """(severity, text) oldest first, and how many were left out (too many, too old);
        the backlog is empty afterwards."""
        fresh = [(sev, text) for at, sev, text in self._texts
                 if now - at <= self._max_age_s]
        left_out = self._dropped + len(self._texts) - len(fresh)
        self._texts.clear()
        self._dropped = 0
        return fresh, left_out
