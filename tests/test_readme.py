"""The README's Python examples run as written (each in a fresh folder).

A ```python block preceded by a line ``<!-- no-run: why -->`` is a fragment
and is skipped; ```pycon blocks are illustrations, not run.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

_BLOCK = re.compile(r"(?P<before>[^\n]*)\n```python\n(?P<code>.*?)\n```", re.S)


def _blocks():
    text = README.read_text(encoding="utf-8")
    out = []
    for m in _BLOCK.finditer(text):
        if m.group("before").strip().startswith("<!-- no-run"):
            continue
        heading = [h for h in re.findall(r"^#+ (.+)$", text[: m.start()], re.M)][-1]
        out.append(pytest.param(m.group("code"), id=heading.lower().replace(" ", "-")[:40]))
    return out


def test_readme_has_examples():
    assert len(_blocks()) >= 6


@pytest.mark.parametrize("code", _blocks())
def test_readme_example_runs(code, tmp_path, monkeypatch):
    (tmp_path / "data_samples").symlink_to(ROOT / "data_samples")
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # examples may show warnings to the reader
        exec(compile(code, str(README), "exec"), {"__name__": "__main__"})
