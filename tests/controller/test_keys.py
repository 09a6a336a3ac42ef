"""controller/keys.py and ``pqlf keygen``: a new key file is 16 random bytes with mode 0600, never over an
existing file; a key file is read only when it is exactly 16 bytes and only its owner may use it; no key
byte is ever printed. Every key here is made in tmp_path."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from controller.errors import KeyFileError
from controller.keys import generate_key, load_key, main
from controller.security import KEY_BYTES, Key
from pqlf.cli import main as pqlf_main


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def leaked_forms(material: bytes) -> list[str]:
    return [material.hex(), material.hex().upper(), repr(material)[2:-1], str(list(material))[1:-1]]


def test_a_new_key_is_16_random_bytes_in_a_file_only_its_owner_may_read(tmp_path: Path) -> None:
    first, second = generate_key(tmp_path / "a.key"), generate_key(tmp_path / "b.key")
    assert mode(first) == 0o600 and mode(second) == 0o600
    assert len(first.read_bytes()) == KEY_BYTES
    assert first.read_bytes() != second.read_bytes()


def test_the_mode_is_0600_whatever_the_umask(tmp_path: Path) -> None:
    previous = os.umask(0o000)
    try:
        assert mode(generate_key(tmp_path / "open-umask.key")) == 0o600
    finally:
        os.umask(previous)


def test_an_existing_file_is_never_overwritten(tmp_path: Path) -> None:
    path = generate_key(tmp_path / "link.key")
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="never overwritten") as raised:
        generate_key(path)
    assert str(path) in str(raised.value)
    assert path.read_bytes() == before


def test_a_symbolic_link_is_not_followed(tmp_path: Path) -> None:
    target = tmp_path / "elsewhere"
    (tmp_path / "link.key").symlink_to(target)
    with pytest.raises(FileExistsError):
        generate_key(tmp_path / "link.key")
    assert not target.exists()


def test_load_reads_the_key_it_wrote_and_hides_it(tmp_path: Path) -> None:
    path = generate_key(tmp_path / "link.key")
    key = load_key(path)
    assert isinstance(key, Key) and key.material() == path.read_bytes() and key.source == str(path)
    for text in (repr(key), str(key)):
        assert str(path) in text
        for form in leaked_forms(path.read_bytes()):
            assert form not in text


@pytest.mark.parametrize("length", [0, 15, 17, 32])
def test_a_key_file_of_another_length_is_refused_naming_the_file_and_the_length(tmp_path: Path, length: int) -> None:
    path = tmp_path / "short.key"
    content = bytes(range(0x61, 0x61 + length))
    path.write_bytes(content)
    path.chmod(0o600)
    with pytest.raises(KeyFileError, match=f"holds {length}") as raised:
        load_key(path)
    assert isinstance(raised.value, ValueError) and str(path) in str(raised.value)
    for form in leaked_forms(content)[: 1 if length else 0]:
        assert form not in str(raised.value)


@pytest.mark.parametrize("file_mode", [0o640, 0o604, 0o620, 0o602, 0o644, 0o666])
def test_a_key_file_group_or_others_may_use_is_refused(tmp_path: Path, file_mode: int) -> None:
    path = generate_key(tmp_path / "open.key")
    path.chmod(file_mode)
    with pytest.raises(KeyFileError, match=f"mode {file_mode:04o}.*chmod 600"):
        load_key(path)
    path.chmod(0o400)  # read-only for its owner is fine
    assert load_key(path).material() == path.read_bytes()


def test_a_folder_or_a_missing_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "dir.key").mkdir(mode=0o700)
    with pytest.raises(KeyFileError, match="regular file"):
        load_key(tmp_path / "dir.key")
    with pytest.raises(FileNotFoundError):
        load_key(tmp_path / "absent.key")


def test_pqlf_keygen_writes_a_key_and_never_prints_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "robot.key"
    assert pqlf_main(["keygen", str(path)]) == 0
    out = capsys.readouterr()
    assert mode(path) == 0o600 and len(path.read_bytes()) == KEY_BYTES
    assert str(path) in out.out
    assert main(["--check", str(path)]) == 0
    checked = capsys.readouterr()
    assert "usable" in checked.out
    assert main([str(path)]) == 1  # a second time: refused, the key kept
    refused = capsys.readouterr()
    assert "never overwritten" in refused.err and str(path) in refused.err
    for text in (out.out, out.err, checked.out, checked.err, refused.out, refused.err):
        for form in leaked_forms(path.read_bytes()):
            assert form not in text


def test_keygen_check_refuses_a_bad_key_file_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.key"
    path.write_bytes(bytes(range(0x30, 0x3C)))
    path.chmod(0o600)
    assert main(["--check", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds 12" in err and "Traceback" not in err
