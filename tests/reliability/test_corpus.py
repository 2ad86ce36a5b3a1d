"""Every bad input of the corpus is refused with the right error, exit code and message, and
leaves no output behind and its input unchanged."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from corpus import CASES, Case, argv_for, library_call

from fusion.cli import main
from fusion.errors import FusionError


def _digest(path: Path) -> str:
    """sha256 of a file, or of a folder's names and contents; "missing" when absent."""
    if not path.exists():
        return "missing"
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        h.update(str(f.relative_to(path.parent)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def test_the_corpus_is_big_enough() -> None:
    assert len(CASES) >= 40


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_bad_input_is_refused_cleanly(
    case: Case, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    out.mkdir()
    bad = case.make(inputs)
    before = _digest(bad)
    listing = sorted(p.name for p in inputs.iterdir())
    capsys.readouterr()

    code = main(argv_for(case, bad, out))

    err = capsys.readouterr().err
    assert code == case.error.exit_code, err
    assert "internal error" not in err
    assert bad.name in err, err
    assert _digest(bad) == before  # the input is byte-for-byte unchanged
    assert sorted(p.name for p in inputs.iterdir()) == listing  # no temp files beside it
    assert list(out.rglob("*")) == []  # nothing partial or temporary in the output folder

    with pytest.raises(FusionError) as info:
        library_call(case, bad, out)
    assert type(info.value) is case.error, repr(info.value)
    assert bad.name in str(info.value)
    if case.field is not None:
        assert getattr(info.value, "field", None) == case.field, repr(info.value)
    assert list(out.rglob("*")) == []
