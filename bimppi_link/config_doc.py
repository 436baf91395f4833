"""Writes docs/configuration.md from the schema: `python -m bimppi_link.config_doc`."""

from __future__ import annotations

import sys

from .config import Config
from .schema import describe

HEADER = """# Vehicle and controller configuration

Generated from the schema in `bimppi_link/config.py` by `python -m bimppi_link.config_doc`
(a test fails when this file and the schema disagree). Two configurations ship in the
package and can be named instead of a path: `paper` (`bimppi_link/data/paper.yaml`, the
default) and `tuned` (`bimppi_link/data/tuned.yaml`), which shows how a file
`extends: paper` and overrides only what it names. Every value is checked when loaded; an
error names the key (`vehicle.mass_kg: must be > 0, got -1.0`) and nothing is used from a
refused file.

| key | type | meaning (units first) |
|---|---|---|
"""


def render() -> str:
    rows = "".join(f"| `{k}` | {t} | {d} |\n" for k, t, d in describe(Config))
    return HEADER + rows


if __name__ == "__main__":
    sys.stdout.write(render())
