"""MAVLink 2 signing keys: a file holding exactly 32 random bytes, readable by its owner only.

The same file is given by path to the ground station (`--signing-key FILE`) and to the
companion, which then refuses unsigned or badly signed commands. Never commit a key.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

KEY_BYTES = 32


class SigningKeyError(ValueError):
    """A key file was refused; the message names the file and the reason."""


def keygen(path: str | Path, *, force: bool = False) -> Path:
    """Write a new random key with mode 0600; refuse to replace a file unless `force`."""
    p = Path(path)
    key = secrets.token_bytes(KEY_BYTES)
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0)
    if not force:
        flags |= os.O_EXCL
    try:
        fd = os.open(p, flags, 0o600)
    except FileExistsError:
        raise SigningKeyError(f"{p}: already exists (use --force to replace it)") from None
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot create ({exc.strerror})") from None
    try:
        os.fchmod(fd, 0o600)  # O_CREAT's mode is masked by umask, and ignored if it existed
        os.write(fd, key)
    finally:
        os.close(fd)
    return p


def load_key(path: str | Path, *, check_permissions: bool = True) -> bytes:
    """Read a key file; refuse a wrong size, or one that others can read (like ssh)."""
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key ({exc.strerror})") from None
    if check_permissions and os.name == "posix" and st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningKeyError(f"{p}: signing key is accessible by group/others "
                        f"(mode {stat.S_IMODE(st.st_mode):04o}); run: chmod 600 {p}")
    if len(data) != KEY_BYTES:
        raise SigningKeyError(f"{p}: a signing key is exactly {KEY_BYTES} bytes, this file has "
                        f"{len(data)} (make one with: bimppi gcs keygen FILE)")
    return data
