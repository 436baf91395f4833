"""Signing key files: 32 bytes, owner-only, never silently replaced."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from bimppi_link.cli import main
from bimppi_link.gcs.keys import KEY_BYTES, SigningKeyError, keygen, load_key


def test_keygen_is_owner_only_and_32_bytes(tmp_path: Path) -> None:
    old = os.umask(0)  # even with a permissive umask
    try:
        path = keygen(tmp_path / "link.key")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(path.read_bytes()) == KEY_BYTES
    assert load_key(path) == path.read_bytes()


def test_keygen_refuses_overwrite_without_force(tmp_path: Path) -> None:
    path = keygen(tmp_path / "k")
    first = path.read_bytes()
    with pytest.raises(SigningKeyError, match="--force"):
        keygen(path)
    assert path.read_bytes() == first
    keygen(path, force=True)
    assert path.read_bytes() != first
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_force_tightens_existing_permissions(tmp_path: Path) -> None:
    path = tmp_path / "k"
    path.write_bytes(b"x")
    path.chmod(0o644)
    keygen(path, force=True)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_keys_differ(tmp_path: Path) -> None:
    assert keygen(tmp_path / "a").read_bytes() != keygen(tmp_path / "b").read_bytes()


def test_load_refuses_open_permissions_and_bad_size(tmp_path: Path) -> None:
    path = keygen(tmp_path / "k")
    path.chmod(0o640)
    with pytest.raises(SigningKeyError, match="chmod 600"):
        load_key(path)
    short = tmp_path / "short"
    short.write_bytes(b"\x01" * 31)
    short.chmod(0o600)
    with pytest.raises(SigningKeyError, match="exactly 32 bytes"):
        load_key(short)
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_key(tmp_path / "missing")


def test_cli_keygen(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "gcs.key"
    assert main(["gcs", "keygen", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert main(["gcs", "keygen", str(path)]) == 1
    assert "already exists" in capsys.readouterr().err
    assert main(["gcs", "keygen", "--force", str(path)]) == 0
