"""The page cache budget of a trajectory file: the kernel's background write-back threshold, read from /proc."""

from __future__ import annotations

import sys

import pytest

from flowseq._writeback import FALLBACK_BYTES, background_threshold, dirty_budget

MiB = 2**20


def _meminfo(free_mib: int, active_mib: int, inactive_mib: int, dirty_kb: int = 0, writeback_kb: int = 0) -> str:
    return (
        f"MemTotal:       {4 * 1024 * 1024} kB\n"
        f"MemFree:        {free_mib * 1024} kB\n"
        f"Active(file):   {active_mib * 1024} kB\n"
        f"Inactive(file): {inactive_mib * 1024} kB\n"
        f"Dirty:          {dirty_kb} kB\n"
        f"Writeback:      {writeback_kb} kB\n"
        "HugePages_Total:       0\n"
    )


def _proc(root, meminfo: str, ratio: int = 10, fixed: int = 0, cgroup: str = "0::/\n"):
    vm = root / "sys" / "vm"
    vm.mkdir(parents=True)
    (root / "self").mkdir()
    (root / "meminfo").write_text(meminfo)
    (vm / "dirty_background_ratio").write_text(f"{ratio}\n")
    (vm / "dirty_background_bytes").write_text(f"{fixed}\n")
    (root / "self" / "cgroup").write_text(cgroup)
    return root


def test_the_threshold_is_the_ratio_of_free_and_file_cache_memory_or_the_fixed_bytes():
    meminfo = {"MemFree": 1000 * MiB, "Active(file)": 300 * MiB, "Inactive(file)": 200 * MiB, "Dirty": 0}
    assert background_threshold(meminfo, 10) == pytest.approx(150 * MiB)  # 10 % of 1500 MiB
    assert background_threshold(meminfo, 10, fixed=64 * MiB) == 64 * MiB  # vm.dirty_background_bytes wins
    # a cgroup whose dirtyable memory is half the machine's: half the threshold; a larger one changes nothing
    assert background_threshold(meminfo, 10, room=750 * MiB) == pytest.approx(75 * MiB)
    assert background_threshold(meminfo, 10, fixed=64 * MiB, room=750 * MiB) == pytest.approx(32 * MiB)
    assert background_threshold(meminfo, 10, room=3000 * MiB) == pytest.approx(150 * MiB)


def test_the_budget_is_half_the_threshold_less_what_is_dirty_already(tmp_path):
    proc = _proc(tmp_path / "proc", _meminfo(1000, 300, 200, dirty_kb=10 * 1024, writeback_kb=5 * 1024))
    assert dirty_budget(proc=proc, cgroup=tmp_path / "none") == 75 * MiB - 15 * MiB
    assert dirty_budget(share=1.0, proc=proc, cgroup=tmp_path / "none") == 150 * MiB - 15 * MiB
    crowded = _proc(tmp_path / "crowded", _meminfo(1000, 300, 200, dirty_kb=100 * 1024))
    assert dirty_budget(proc=crowded, cgroup=tmp_path / "none") == 0  # more dirty than half the threshold: nothing left


def test_a_cgroup_v2_limit_takes_the_least_room_of_the_cgroup_and_its_parents(tmp_path):
    root = tmp_path / "cgroup"
    leaf = root / "a" / "b"
    leaf.mkdir(parents=True)
    (leaf / "memory.stat").write_text(f"anon 123\nfile {100 * MiB}\nfile_dirty 0\n")
    (leaf / "memory.max").write_text(f"{600 * MiB}\n")  # 200 MiB of room here
    (leaf / "memory.current").write_text(f"{400 * MiB}\n")
    (leaf.parent / "memory.max").write_text(f"{1024 * MiB}\n")  # 74 MiB in the parent: the least
    (leaf.parent / "memory.current").write_text(f"{950 * MiB}\n")
    (root / "memory.stat").write_text("file 0\n")  # the root has no memory.max
    proc = _proc(tmp_path / "proc", _meminfo(1000, 300, 200), cgroup="12:memory:/x\n0::/a/b\n")
    room = (100 + 74) * MiB  # the cgroup's file cache and the least room
    assert dirty_budget(proc=proc, cgroup=root) == int(0.5 * 150 * MiB * room / (1500 * MiB))
    unlimited = _proc(tmp_path / "proc2", _meminfo(1000, 300, 200), cgroup="0::/\n")
    assert dirty_budget(proc=unlimited, cgroup=root) == 75 * MiB  # the root: no limit to apply


def test_where_proc_does_not_say_the_budget_is_the_fallback(tmp_path):
    assert dirty_budget(proc=tmp_path / "missing") == FALLBACK_BYTES
    broken = _proc(tmp_path / "proc", "MemTotal: 1 kB\n")  # no MemFree
    assert dirty_budget(proc=broken) == FALLBACK_BYTES


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux /proc")
def test_this_machines_budget_is_under_half_its_memory():
    with open("/proc/sys/vm/dirty_background_bytes") as fh:
        if int(fh.read()):
            pytest.skip("vm.dirty_background_bytes is set: the threshold is not a share of the memory")
    with open("/proc/meminfo") as fh:
        total = int(next(line for line in fh if line.startswith("MemTotal:")).split()[1]) * 1024
    assert 0 <= dirty_budget() <= total / 2
