"""``python -m sim_stub plot`` names the map ``--world`` as ``python -m hil`` does; ``--map`` still works."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_stub.cli import main


@pytest.mark.parametrize(("flag", "warned"), [("--world", False), ("--map", True)])
def test_world_and_its_deprecated_alias(
    tmp_path: Path, flag: str, warned: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "p.png"
    assert main(["plot", flag, "regular", "--obstacles", "50", "--seed", "1", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "regular50-s1" in captured.out and out.stat().st_size > 1000
    assert ("--map is deprecated, use --world" in captured.err) == warned
