"""flowseq where the POSIX calls it uses are missing (Windows): no ``resource``, ``os.pwrite``, ``os.statvfs``.

The machines flowseq is tested on have them all; these tests take them
away, in a fresh process (so that importing flowseq is tested too) or in
this one, and check that the library still imports, writes and explains.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

import flowseq
from flowseq.io import _atomic
from flowseq.tracking import classic

NO_POSIX = """
import os, sys
sys.modules["resource"] = None  # import resource: ImportError, as on Windows
for name in ("pwrite", "statvfs", "O_DIRECT"):
    if hasattr(os, name):
        delattr(os, name)
import numpy as np
import flowseq
from flowseq.tracking import classic
classic._fallocate = lambda: None  # (functools.cache'd: the C library's fallocate taken away too)
grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (6, 5, 4))
field = flowseq.make_field(grid, {"U_fluid": np.broadcast_to([0.2, -0.1, 0.05], grid.shape + (3,)).copy()})
drag = flowseq.DragForce(field, flowseq.SchillerNaumann(1e-6, 1000.0), region=flowseq.Block(0, 1, 0, 1, 0, 1))
rng = np.random.default_rng(4)
pos = rng.uniform(0.2, 0.8, (50, 3))
kw = dict(t_end=0.05, dt=0.005)
memory = flowseq.track(drag, pos, np.zeros((50, 3)), np.full(50, 1e-4), 2500.0, **kw)
with flowseq.track(drag, pos, np.zeros((50, 3)), np.full(50, 1e-4), 2500.0, output=sys.argv[1], **kw) as ds:
    for name in ("x", "y", "z", "vx", "vy", "vz", "time"):
        np.testing.assert_array_equal(ds[name].values, memory[name].values, err_msg=name)
    print(ds.sizes["obs"])
"""


def test_flowseq_imports_and_records_without_resource_pwrite_statvfs_or_fallocate(tmp_path):
    root = Path(flowseq.__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")])))
    proc = subprocess.run(
        [sys.executable, "-c", NO_POSIX, str(tmp_path / "t.nc")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["11"]  # the initial state and 10 steps, each as track recorded it in memory


def test_the_seek_and_write_fallback_writes_where_pwrite_would(tmp_path, monkeypatch):
    path = tmp_path / "f.bin"
    path.write_bytes(bytes(64))
    fd = os.open(path, os.O_RDWR | getattr(os, "O_BINARY", 0))
    try:
        monkeypatch.delattr(os, "pwrite")
        classic._write_all(fd, memoryview(b"\n\r\nabc"), 10, piece=2)  # in pieces, bytes as they are (no text mode)
        assert os.lseek(fd, 0, os.SEEK_CUR) == 16
    finally:
        os.close(fd)
    data = path.read_bytes()
    assert data[10:16] == b"\n\r\nabc" and data[:10] == bytes(10) and data[16:] == bytes(48)


def test_without_resource_a_full_file_is_said_without_the_limit(monkeypatch, tmp_path):
    monkeypatch.setattr(_atomic, "resource", None)
    assert _atomic._size_limit() is None
    code, reason = _atomic.os_reason(OSError(errno.EFBIG, "File too large"), tmp_path / "x")
    assert (code, reason) == (errno.EFBIG, "file too large")
    monkeypatch.delattr(os, "statvfs")
    assert _atomic._probe(tmp_path / "x") is None  # no limit, no disk to ask: no guess


@pytest.mark.skipif(not hasattr(os, "statvfs"), reason="a POSIX system: resource and statvfs exist")
def test_with_resource_the_limit_is_said(monkeypatch):
    import resource

    monkeypatch.setattr(_atomic.resource, "getrlimit", lambda what: (123456, resource.RLIM_INFINITY))
    assert _atomic._size_limit() == 123456
    code, reason = _atomic.os_reason(OSError(errno.EFBIG, "File too large"))
    assert reason == "file too large (the file-size limit, ulimit -f, is 123456 bytes)"
    monkeypatch.setattr(_atomic.resource, "getrlimit", lambda what: (resource.RLIM_INFINITY,) * 2)
    assert _atomic._size_limit() is None


def test_the_record_file_is_opened_binary(tmp_path, monkeypatch):
    """Where os.O_BINARY exists (Windows), the trajectory writer's file is opened with it: no newline translation."""
    import numpy as np

    from flowseq.tracking.outputs import TrajectoryWriter

    marker = 1 << 29  # a flag Linux does not use, standing for Windows' O_BINARY
    seen = []
    real = os.open

    def spy(path, flags, *args, **kwargs):
        seen.append((str(path), flags))
        return real(path, flags & ~marker, *args, **kwargs)

    monkeypatch.setattr(os, "O_BINARY", marker, raising=False)
    monkeypatch.setattr(os, "open", spy)
    w = TrajectoryWriter(tmp_path / "t.nc", 3, flush_every=10)
    block = w.new_block(1)
    block.start(0)
    block.put_time(0, "time", 0.0)
    block.put(0, "x", np.ones((3, 3)))
    block.put(0, "vx", np.zeros((3, 3)))
    block.k = 1
    w.append_records(block)
    w.close()
    opened = [flags for path, flags in seen if path.endswith(".nc") or ".nc." in path]
    assert opened and all(flags & marker for flags in opened), seen
