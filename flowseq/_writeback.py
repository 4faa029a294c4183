"""How much a writer may leave in the page cache before Linux writes it back while the writer runs.

Linux writes dirty pages back in the background once the system's dirty
data passes ``vm.dirty_background_bytes``, or (when that is 0, the default)
``vm.dirty_background_ratio`` percent (10 by default) of the memory it
counts as dirtyable: the free pages and the file cache, ``MemFree +
Active(file) + Inactive(file)`` in ``/proc/meminfo`` (or half the threshold
where writers are throttled, ``vm.dirty_ratio`` or ``vm.dirty_bytes``,
when it is not below that one).  In a cgroup v2 with a limit (``memory.max`` or
``memory.high``: a container's), the same share of the cgroup's room: its
file cache and what it may still take (the limit less ``memory.current``,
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

__all__ = ["FALLBACK_BYTES", "SETTINGS", "background_threshold", "dirty_budget"]

#: the budget where the kernel's threshold cannot be read [bytes] (the fixed value flowseq used before):
#: half the default background threshold of a machine with 5 GB of free memory and file cache
FALLBACK_BYTES = 256 * 2**20


#: the kernel's settings the threshold comes from (``/proc/sys/vm``)
SETTINGS = ("dirty_background_ratio", "dirty_background_bytes", "dirty_ratio", "dirty_bytes")


def background_threshold(meminfo: Mapping[str, int], vm: Mapping[str, int], room: int | None = None) -> float:
    """The dirty data [bytes] past which the kernel writes back in the background.

    ``meminfo`` maps the fields of ``/proc/meminfo`` to bytes; ``vm`` maps
    :data:`SETTINGS` to their values.  A ``*_bytes`` setting other than 0
    replaces its ``*_ratio``; a background threshold at or above the one
    where writers are throttled (``dirty_ratio``, ``dirty_bytes``) is taken
    as half of that one, as the kernel does.  ``room`` is a cgroup's
    dirtyable memory [bytes] (None: no limit), which scales the threshold
    down by its share of the machine's, as the kernel does for the cgroup's
    own writers.  (The kernel also leaves out its reserved pages, which
    ``/proc/meminfo`` does not show: this is a little above its figure.)
    """
    dirtyable = meminfo["MemFree"] + meminfo.get("Active(file)", 0) + meminfo.get("Inactive(file)", 0)

    def limit(kind: str) -> float:
        fixed = vm[f"{kind}_bytes"]
        return float(fixed) if fixed > 0 else vm[f"{kind}_ratio"] / 100 * dirtyable

    background, throttled = limit("dirty_background"), limit("dirty")
    if background >= throttled:
        background = throttled / 2
    if room is not None and dirtyable > 0:
        background *= min(1.0, max(0, room) / dirtyable)
    return background


def dirty_budget(
    share: float = 0.5, proc: str | os.PathLike = "/proc", cgroup: str | os.PathLike = "/sys/fs/cgroup"
) -> int:
    """The bytes one file may add to the page cache with the kernel's background write back not started.

    ``share`` of :func:`background_threshold`, less the machine's data
    already dirty or under write back; 0 when there is that much already.
    ``proc`` and ``cgroup`` are where ``/proc`` and the cgroup v2 hierarchy
    are (other roots for tests).  :data:`FALLBACK_BYTES` where they cannot be
    read (whatever is wrong there: a guess about the page cache is no reason
    to fail a run).
    """
    proc = Path(proc)
    try:
        meminfo = _meminfo((proc / "meminfo").read_text())
        vm = {name: int((proc / "sys" / "vm" / name).read_text()) for name in SETTINGS}
        room = _cgroup_room((proc / "self" / "cgroup").read_text(), Path(cgroup))
        threshold = background_threshold(meminfo, vm, room)
    except (OSError, ValueError, LookupError):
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

    A cgroup's room is the lower of ``memory.max`` and ``memory.high`` less
    ``memory.current``; a level without a limit, or whose files cannot be
    read, is passed over.  None when no level below the root has a limit
    (none set, cgroup v1 only, or the hierarchy not mounted at ``root``).
    """
    path = next((line[3:] for line in self_cgroup.splitlines() if line.startswith("0::")), None)
    if path is None:
        return None
    here = root / path.strip().lstrip("/")
    try:
        stat = dict(line.split(maxsplit=1) for line in (here / "memory.stat").read_text().splitlines() if " " in line)
        file_cache = int(stat.get("active_file", 0)) + int(stat.get("inactive_file", 0))
    except (OSError, ValueError):
        return None
    headroom = None
    while here != root and root in here.parents:
        try:
            ceiling = min(_limit(here / "memory.max"), _limit(here / "memory.high"))
            if ceiling < float("inf"):
                room = int(ceiling) - int((here / "memory.current").read_text())
                headroom = room if headroom is None else min(headroom, room)
        except (OSError, ValueError):
            pass
        here = here.parent
    return None if headroom is None else file_cache + max(0, headroom)


def _limit(path: Path) -> float:
    """A cgroup's ``memory.max`` or ``memory.high`` [bytes]: infinite for ``max``, or where the file is missing."""
    try:
        text = path.read_text().strip()
    except FileNotFoundError:
        return float("inf")
    return float("inf") if text == "max" else int(text)
