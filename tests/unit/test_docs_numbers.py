"""Numbers and names that README.md and docs/ quote from the code, checked against it.

Each claim is a pattern in a file with one group; it must be found (a rewording that drops
it fails here, so the claim is moved, not lost) and every match must equal what the code
says. Figures measured in runs (errors, timings) are not here: they are results, dated in
the text, not facts of the code.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest

from bimppi_link import demo, protocol
from bimppi_link.link import disk_writer, logs, node
from bimppi_link.link.logs import SAMPLE_HEADER
from bimppi_link.schema import CONFIG_ERROR_EXIT
from sitl import server, session

ROOT = Path(__file__).resolve().parents[2]
NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
                "ten", "eleven", "twelve")
PATCHES = sorted((ROOT / "firmware_patch" / "patches").glob("*.patch"))
DOCS = sorted(p.relative_to(ROOT).as_posix() for p in
              [ROOT / "README.md", ROOT / "firmware_patch" / "README.md",
               *(ROOT / "docs").glob("*.md")])


def _number(text: str) -> float:
    return float(NUMBER_WORDS.index(text.lower())) if text.lower() in NUMBER_WORDS \
        else float(text)


# (file, pattern with one group, what the code says, how the group reads)
CLAIMS: list[tuple[str, str, object, Callable[[str], object]]] = [
    ("README.md", r"at the demo's default\s+speedup of (\d+(?:\.\d+)?)",
     demo.DEFAULT_SPEEDUP, float),
    ("docs/companion.md", r"`--speedup`, default (\d+(?:\.\d+)?)", demo.DEFAULT_SPEEDUP, float),
    ("docs/companion.md", r"`--error-bound` \(default (\d+(?:\.\d+)?) deg\)",
     demo.DEFAULT_ERROR_BOUND_DEG, float),
    ("docs/install.md", r"RestartPreventExitStatus=(\d+)", CONFIG_ERROR_EXIT, int),
    ("docs/install.md", r"status=(\d+)/INVALIDARGUMENT", CONFIG_ERROR_EXIT, int),
    ("docs/contract.md", r"MAVLink contract, version (\d+)", protocol.CONTRACT_VERSION, int),
    ("docs/contract-tests.md", r"MAVLink contract v(\d+)", protocol.CONTRACT_VERSION, int),
    ("docs/firmware.md", r"MAVLink contract \(v(\d+)\)", protocol.CONTRACT_VERSION, int),
    ("README.md", r"side of the contract \(v(\d+)\)", protocol.CONTRACT_VERSION, int),
    ("firmware_patch/README.md", r"\(contract v(\d+);", protocol.CONTRACT_VERSION, int),
    ("docs/companion.md", r"^ *(t_s,phi_rad,\S+)$", SAMPLE_HEADER, str),
    ("docs/gcs.md", r"`(t_s,phi_rad,[^`]+)`", SAMPLE_HEADER, str),
    ("docs/sitl.md", r"GCS port serves (?:up to|at most) (\d+)", server.MAX_PEERS, int),
    ("docs/sitl.md", r"127\.0\.0\.1:\d+, up to (\d+) at once", server.MAX_PEERS, int),
    ("docs/sitl.md", r"`--gcs-port`, default (\d+)", session.DEFAULT_GCS_PORT, int),
    ("docs/sitl.md", r"SIGKILL after (\d+(?:\.\d+)?) s", session.STOP_GRACE_S, float),
    ("docs/sitl.md", r"INSP_TMO_MS.{0,40}?(\d+\.\.\d+) ms",
     "..".join(map(str, protocol.INSP_TMO_MS_RANGE)), str),
    ("docs/companion.md", r"\((\d+) writes waiting\)", disk_writer.MAX_BACKLOG, int),
    ("docs/companion.md", r"the writer gets (\d+(?:\.\d+)?) s", node.DISK_CLOSE_TIMEOUT_S,
     float),
    ("docs/companion.md", r"Up to (\d+) lines wait", logs.STDERR_BACKLOG, int),
    ("docs/companion.md", r"At exit the thread\s+gets (\d+(?:\.\d+)?) s",
     logs.STDERR_CLOSE_TIMEOUT_S, float),
    ("docs/performance.md", r"Its backlog is bounded \((\d+)\s+writes",
     disk_writer.MAX_BACKLOG, int),
    ("docs/performance.md", r"a bounded queue of (\d+)\)", logs.STDERR_BACKLOG, int),
]


@pytest.mark.parametrize(("path", "pattern", "expected", "read"), CLAIMS,
                         ids=[f"{c[0]}:{c[1][:30]}" for c in CLAIMS])
def test_a_quoted_value_is_the_codes(path: str, pattern: str, expected: object,
                                     read: Callable[[str], object]) -> None:
    found = [read(m) for m in re.findall(pattern, (ROOT / path).read_text(encoding="utf-8"),
                                         flags=re.MULTILINE)]
    assert found, f"{path}: {pattern!r} no longer found: reworded? move the claim here"
    assert all(v == expected for v in found), f"{path}: says {found}, the code {expected!r}"


def test_every_mention_of_the_patch_count_is_the_series_length() -> None:
    assert PATCHES, "firmware_patch/patches holds no patch"
    words = "|".join(NUMBER_WORDS)
    pattern = re.compile(rf"\b({words}|\d+)[- ]patch(?:es\b| series\b)", re.IGNORECASE)
    mentions = {path: [_number(m) for m in pattern.findall((ROOT / path).read_text("utf-8"))]
                for path in DOCS}
    assert any(mentions.values()), "no document says how many patches there are"
    wrong = {p: m for p, m in mentions.items() if any(n != len(PATCHES) for n in m)}
    assert not wrong, f"the series has {len(PATCHES)} patches; the docs say {wrong}"


def test_the_demo_json_keys_are_the_documented_ones() -> None:
    text = (ROOT / "docs" / "companion.md").read_text(encoding="utf-8")
    table = text.split("`--json` prints one object with these keys", 1)[1].split("\n\n", 2)[1]
    documented = [key for line in table.splitlines()[2:]
                  for key in re.findall(r"`([a-z_]+)`", line.split("|")[1])]
    assert sorted(documented) == sorted(demo.JSON_KEYS)
