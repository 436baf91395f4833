"""The firmware patch repeats the contract's numbers in C++; check them against protocol.py,
so that the two cannot drift apart unnoticed."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bimppi_link import protocol as p

ROOT = Path(__file__).resolve().parents[2]
PATCHES = sorted((ROOT / "firmware_patch" / "patches").glob("*.patch"))
PARAMS = ROOT / "firmware_patch" / "params" / "bimppi.parm"


def added_lines() -> str:
    """What the whole series adds, net: a line a later patch removes again is gone."""
    from collections import Counter

    net: Counter[str] = Counter()
    order: list[str] = []
    for patch in PATCHES:
        for line in patch.read_text(encoding="utf-8").splitlines():
            if line.startswith("+") and not line.startswith("+++"):
                net[line[1:]] += 1
                order.append(line[1:])
            elif line.startswith("-") and not line.startswith("---") and net[line[1:]] > 0:
                net[line[1:]] -= 1
    kept = []
    for line in order:
        if net[line] > 0:
            kept.append(line)
            net[line] -= 1
    return "\n".join(kept)


@pytest.fixture(scope="module")
def source() -> str:
    assert PATCHES, "firmware_patch/patches holds no patch"
    return added_lines()


def constant(source: str, pattern: str) -> str:
    match = re.search(pattern, source)
    assert match, f"not found in the patch series: {pattern}"
    return match.group(1)


def test_series_is_numbered_without_gaps() -> None:
    numbers = [int(patch.name[:4]) for patch in PATCHES]
    assert numbers == list(range(1, len(numbers) + 1))


def test_mode_numbers_and_names(source: str) -> None:
    assert int(constant(source, r"REVERSE\s*=\s*(\d+)")) == p.CopterMode.REVERSE
    assert int(constant(source, r"INSPECT\s*=\s*(\d+)")) == p.CopterMode.INSPECT
    names = set(re.findall(r'name4\(\) const override \{ return "(\w+)"; \}', source))
    assert set(p.MODE_NAME4.values()) <= names


def test_stream_constants(source: str) -> None:
    assert int(constant(source, r"ACTUATOR_GROUP = (\d+);")) == p.ACTUATOR_GROUP
    assert int(constant(source, r"ENTRY_FRAMES = (\d+);")) == p.ENTRY_FRAMES
    assert int(constant(source, r"ENTRY_WINDOW_MS = (\d+);")) == p.ENTRY_WINDOW_MS
    assert int(constant(source, r"RESUME_FRAMES = (\d+);")) == p.RESUME_FRAMES
    default = constant(source, r'AP_GROUPINFO\("TMO_MS",\s*\d+,\s*ModeInspect,\s*\w+,\s*(\d+)\)')
    assert int(default) == p.INSP_TMO_MS_DEFAULT


def test_rejection_reasons_share_their_numbers(source: str) -> None:
    for reason in p.FrameRejection:
        assert int(constant(source, rf"\b{reason.name}\s*=\s*(\d+),")) == reason.value


def test_statustexts(source: str) -> None:
    assert f'"{p.TEXT_STREAM_LOST}"' in source
    assert f'"{p.TEXT_STREAM_RESUMED}"' in source


def test_hold_uses_the_raw_stick_on_the_contract_scale(source: str) -> None:
    # protocol.hold_pwm: t = (raw RC3 - 1000) / 1000, never the calibrated control_in.
    assert "channel_throttle->get_radio_in() - 1000" in source
    assert "channel_throttle->get_control_in()" not in source


def test_parameter_file_matches_the_contract() -> None:
    values = {}
    for line in PARAMS.read_text(encoding="utf-8").splitlines():
        fields = line.split("#", 1)[0].split()
        if len(fields) >= 2:
            values[fields[0]] = float(fields[1])
    assert values["MOT_PWM_MIN"] == p.PWM_MIN and values["MOT_PWM_MAX"] == p.PWM_MAX
    assert values["INSP_TMO_MS"] == p.INSP_TMO_MS_DEFAULT
    assert values["MOT_BIDIR"] == 1
