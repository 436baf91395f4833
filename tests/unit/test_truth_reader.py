"""Reading a SITL truth log that is still being written (buffered, possibly mid-line)."""

from __future__ import annotations

from pathlib import Path

from bimppi_link.demo import last_contact


def test_last_complete_row_wins_over_a_partial_line(tmp_path: Path) -> None:
    f = tmp_path / "truth.csv"
    f.write_text("t_s,contact,z_m\n0.1,pipe,1.3\n0.2,floor,0.09\n0.3,flo")
    assert last_contact(f) == "floor"
    f.write_text("t_s,contact,z_m\n0.1,pipe,1.3\n0.2,air,1.0\n")
    assert last_contact(f) == "air"


def test_nothing_yet(tmp_path: Path) -> None:
    assert last_contact(tmp_path / "missing.csv") is None
    f = tmp_path / "truth.csv"
    f.write_text("t_s,contact,z_m\n0.1,pi")
    assert last_contact(f) is None
    f.write_text("t_s,x\n1,2\n")
    assert last_contact(f) is None
