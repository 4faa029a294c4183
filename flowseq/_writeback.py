"""How much a writer may leave in the page cache before Linux writes it back while the writer runs.

Linux writes dirty pages back in the background once the system's dirty
data passes ``vm.dirty_background_bytes``, or (when that is 0, the default)
``vm.dirty_background_ratio`` percent (10 by default) of the memory it
counts as dirtyable: the free pages and the file cache, ``MemFree +
Active(file) + Inactive(file)`` in ``/proc/meminfo``.  In a cgroup v2 with a
``memory.max`` (a container's limit), the same share of the cgroup's room:
its file cache and what it may still take (``memory.max - memory.current``,
the least of it and its parents').  Data written under that threshold is
copied into the page cache and written to the disk later (after
``vm.dirty_expire_centisecs``, or when the threshold is passed): a run that
ends before then pays the copy only.

:func:`dirty_budget` is the part of that threshold one file may fill: a
share of it (half: other writers, and the run before, count too) less the
data already dirty or being written back.  Where ``/proc`` does not say
(another system, a restricted container), :data:`FALLBACK_BYTES`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["FALLBACK_BYTES", "background_threshold", "dirty_budget"]

#: the budget where the kernel's threshold cannot be read [bytes]: well under the default threshold
#: of any machine with 3 GB of memory or more
FALLBACK_BYTES = 256 * 2**20


def background_threshold(meminfo: Mapping[str, int], ratio: int, fixed: int = 0, room: int | None = None) -> float:
    """The dirty data [bytes] past which the kernel writes back in the background.

    ``meminfo`` maps the fields of ``/proc/meminfo`` to bytes; ``ratio`` and
    ``fixed`` are ``vm.dirty_background_ratio`` and
    ``vm.dirty_background_bytes``; ``room`` is a cgroup's dirtyable memory
    [bytes] (None: no limit), which scales the threshold down by its share
    of the machine's, as the kernel does for the cgroup's own writers.
    """
    dirtyable = meminfo["MemFree"] + meminfo.get("Active(file)", 0) + meminfo.get("Inactive(file)", 0)
    threshold = float(fixed) if fixed > 0 else ratio / 100 * dirtyable
    if room is not None and dirtyable > 0:
        threshold *= min(1.0, max(0, room) / dirtyable)
    return threshold


def dirty_budget(
    share: float = 0.5, proc: str | os.PathLike = "/proc", cgroup: str | os.PathLike = "/sys/fs/cgroup"
) -> int:
    """The bytes one file may add to the page cache with the kernel's background write back not started.

    ``share`` of :func:`background_threshold`, less the machine's data
    already dirty or under write back; 0 when there is that much already.
    ``proc`` and ``cgroup`` are where ``/proc`` and the cgroup v2 hierarchy
    are (other roots for tests).  :data:`FALLBACK_BYTES` where they cannot be
    read.
    """
    proc = Path(proc)
    try:
        meminfo = _meminfo((proc / "meminfo").read_text())
        vm = proc / "sys" / "vm"
        ratio = int((vm / "dirty_background_ratio").read_text())
        fixed = int((vm / "dirty_background_bytes").read_text())
        room = _cgroup_room((proc / "self" / "cgroup").read_text(), Path(cgroup))
        threshold = background_threshold(meminfo, ratio, fixed, room)
    except (OSError, ValueError, KeyError):
        return FALLBACK_BYTES
    dirty = meminfo.get("Dirty", 0) + meminfo.get("Writeback", 0)
    return max(0, int(share * threshold) - dirty)


def _meminfo(text: str) -> dict[str, int]:
    """``/proc/meminfo`` as bytes (its values are kB)."""
    out = {}
    for line in text.splitlines():
        name, _, value = line.partition(":")
        fields = value.split()
        if fields:
            out[name.strip()] = int(fields[0]) * (1024 if fields[1:] == ["kB"] else 1)
    return out


def _cgroup_room(self_cgroup: str, root: Path) -> int | None:
    """The dirtyable memory of this process's cgroup v2 [bytes]: its file cache and the least room up to the root.

    None when it has no ``memory.max`` below the root (no limit, cgroup v1 only,
    or the hierarchy not mounted at ``root``).
    """
    path = next((line[3:] for line in self_cgroup.splitlines() if line.startswith("0::")), None)
    if path is None:
        return None
    here = root / path.strip().lstrip("/")
    stat = here / "memory.stat"
    if not stat.is_file():
        return None
    file_cache = next((int(line.split()[1]) for line in stat.read_text().splitlines() if line.startswith("file ")), 0)
    headroom = None
    while True:
        limit = here / "memory.max"
        if limit.is_file():
            text = limit.read_text().strip()
            if text != "max":
                room = int(text) - int((here / "memory.current").read_text())
                headroom = room if headroom is None else min(headroom, room)
        if here == root or root not in here.parents:
            break
        here = here.parent
    return None if headroom is None else file_cache + max(0, headroom)
