"""The generalisation check's command line: refused without its seeds, or a bad count."""

from __future__ import annotations

import pytest

from . import generalisation


def test_refused_without_the_hash_seed(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("PYTHONHASHSEED", raising=False)
    assert generalisation.main([]) == 2
    assert "PYTHONHASHSEED=0" in capsys.readouterr().err


@pytest.mark.parametrize("arg", ["0", "-3", "many"])
def test_a_bad_frame_count_is_a_usage_error(
    arg: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("PYTHONHASHSEED", "0")
    assert generalisation.main([arg]) == 2
    err = capsys.readouterr().err.strip()
    assert "positive integer" in err and "\n" not in err
