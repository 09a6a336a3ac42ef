"""Link keys on disk: make one (``pqlf keygen FILE``), read one.

A key file is exactly 16 random bytes (AES-128), nothing else: no header, no encoding. It is created
with mode 0600 and never over an existing file (:func:`generate_key`); :func:`load_key` reads it only
when no one but its owner may read or write it, the way ssh treats a private key (a key others can read
is as good as published: it is refused, not warned about). Nothing here prints, logs or raises with a
key byte: errors name the file, its length or its mode. The threat model and key handling:
``docs/SECURITY.md``.
"""

from __future__ import annotations

import argparse
import errno
import os
import secrets
import stat
import sys
from pathlib import Path
from typing import Final

from controller.cli_args import HelpFormatter
from controller.errors import KeyFileError
from controller.security import KEY_BYTES, Key

KEY_FILE_MODE: Final = 0o600
"""Owner read and write, nothing for group and others."""
_OPEN_TO_OTHERS: Final = stat.S_IRWXG | stat.S_IRWXO


def generate_key(path: str | os.PathLike[str]) -> Path:
    """A new key from the operating system's CSPRNG, written to a new file ``path`` with mode 0600.

    Raises :class:`FileExistsError` (naming the file) when ``path`` exists: a key is never
    overwritten, nor written through a symbolic link. Returns the path.
    """
    target = Path(path)
    flags = os.O_CREAT | os.O_EXCL | os.O_WRONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(target, flags, KEY_FILE_MODE)
    except FileExistsError:
        raise FileExistsError(
            errno.EEXIST, "a key file is never overwritten: remove it first to replace the key", str(target)
        ) from None
    try:
        os.fchmod(fd, KEY_FILE_MODE)  # exactly 0600 whatever the umask took away
        material = secrets.token_bytes(KEY_BYTES)
        written = 0
        while written < KEY_BYTES:
            written += os.write(fd, material[written:])
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        target.unlink(missing_ok=True)
        raise
    os.close(fd)
    return target


def random_key(source: str = "memory") -> Key:
    """A new key from the operating system's CSPRNG that exists in memory only: for the HIL bench and the
    tests, whose two link ends run in one process (``source`` names it in messages)."""
    return Key(secrets.token_bytes(KEY_BYTES), source=source)


def load_key(path: str | os.PathLike[str]) -> Key:
    """The key in file ``path``.

    Raises :class:`~controller.errors.KeyFileError` (a :class:`ValueError`) when the file is not a
    regular file, may be read or written by its group or others (``chmod 600 FILE``), or does not hold
    exactly 16 bytes (the message names the file and its length, never a byte); :class:`OSError` when
    it cannot be opened.
    """
    source = Path(path)
    fd = os.open(source, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    try:
        info = os.fstat(fd)  # the file opened, not whatever the name points to by now
        if not stat.S_ISREG(info.st_mode):
            raise KeyFileError(f"{source}: a key file is a regular file")
        if info.st_mode & _OPEN_TO_OTHERS:
            raise KeyFileError(
                f"{source}: mode {stat.S_IMODE(info.st_mode):04o} lets group or others at the key; "
                f"refused (chmod 600 {source}, and replace the key if others may have read it)"
            )
        if info.st_size != KEY_BYTES:
            raise KeyFileError(f"{source}: a key file holds exactly {KEY_BYTES} bytes, this one holds {info.st_size}")
        material = b""
        while len(material) <= KEY_BYTES:
            chunk = os.read(fd, KEY_BYTES + 1 - len(material))
            if not chunk:
                break
            material += chunk
    finally:
        os.close(fd)
    if len(material) != KEY_BYTES:  # the file changed under us
        raise KeyFileError(f"{source}: a key file holds exactly {KEY_BYTES} bytes, read {len(material)}")
    return Key(material, source=str(source))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pqlf keygen",
        description="Write a new 16-byte AES-128 link key to FILE (mode 0600), from the operating system's\n"
        "random source. FILE must not exist: a key is never overwritten. The key is not printed.",
        epilog="Provision the same file to both ends of a link; keep it out of the repository, artefacts and\n"
        "logs (docs/SECURITY.md).",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="the new key file")
    parser.add_argument(
        "--check", action="store_true", help="read FILE as the controller will (mode and length) instead"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.check:
            key = load_key(args.file)
            print(f"{key.source}: a {KEY_BYTES}-byte key that only its owner may read: usable")
        else:
            generate_key(args.file)
            print(f"wrote a new {KEY_BYTES}-byte key to {args.file} (mode {KEY_FILE_MODE:04o})")
    except (OSError, ValueError) as error:
        print(f"pqlf keygen: error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
