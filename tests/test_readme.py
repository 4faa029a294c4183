"""The README's Python examples and its command-line block run as written (each in a fresh folder).

A ```python block preceded by a line ``<!-- no-run: why -->`` is a fragment
and is skipped; ```pycon blocks are illustrations, not run.  A ```bash block
preceded by a line ``<!-- cli: ... -->`` is run by bash, line after line
(``set -e``), with ``flowseq`` being this checkout's ``python -m flowseq``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

_BLOCK = re.compile(r"(?P<before>[^\n]*)\n```python\n(?P<code>.*?)\n```", re.S)
_CLI_BLOCK = re.compile(r"<!-- cli:[^\n]*-->\n```bash\n(?P<code>.*?)\n```", re.S)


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


def test_readme_starts_with_the_two_commands():
    head = README.read_text(encoding="utf-8").split("```bash\n", 1)[1].split("\n```", 1)[0].splitlines()
    assert head == [
        'python -m pip install ".[plot]" && flowseq track',
        'python -m pip install ".[test]" && python -m pytest',
    ]


def test_readme_cli_block_runs(tmp_path):
    blocks = _CLI_BLOCK.findall(README.read_text(encoding="utf-8"))
    assert len(blocks) == 1
    (tmp_path / "data_samples").symlink_to(ROOT / "data_samples")
    script = f'set -e\nflowseq() {{ "{sys.executable}" -m flowseq "$@"; }}\n' + blocks[0]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "flowseq: error" not in done.stderr
    for name in ("U.nc", "U.h5", "vortex.nc", "coords.txt", "forces.csv", "forces.nc", "sample.nc", "sample.png"):
        assert (tmp_path / name).is_file(), name
    assert (tmp_path / "sand_vtk" / "particles.pvd").is_file()
