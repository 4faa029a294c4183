"""The page cache budget of a trajectory file: the kernel's background write-back threshold, read from /proc."""

from __future__ import annotations

import sys

import pytest

from flowseq._writeback import FALLBACK_BYTES, SETTINGS, background_threshold, dirty_budget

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


def _vm(ratio: int = 10, fixed: int = 0, hard_ratio: int = 20, hard_bytes: int = 0) -> dict[str, int]:
    return dict(zip(SETTINGS, (ratio, fixed, hard_ratio, hard_bytes)))


def _proc(root, meminfo: str, cgroup: str = "0::/\n", **vm):
    (root / "sys" / "vm").mkdir(parents=True)
    (root / "self").mkdir()
    (root / "meminfo").write_text(meminfo)
    for name, value in _vm(**vm).items():
        (root / "sys" / "vm" / name).write_text(f"{value}\n")
    (root / "self" / "cgroup").write_text(cgroup)
    return root


def test_the_threshold_is_the_ratio_of_free_and_file_cache_memory_or_the_fixed_bytes():
    meminfo = {"MemFree": 1000 * MiB, "Active(file)": 300 * MiB, "Inactive(file)": 200 * MiB, "Dirty": 0}
    assert background_threshold(meminfo, _vm(10)) == pytest.approx(150 * MiB)  # 10 % of 1500 MiB
    assert background_threshold(meminfo, _vm(5)) == pytest.approx(75 * MiB)
    assert background_threshold(meminfo, _vm(10, fixed=64 * MiB)) == 64 * MiB  # vm.dirty_background_bytes wins
    # at or above the throttling threshold: half of that one
    assert background_threshold(meminfo, _vm(10, hard_ratio=10)) == pytest.approx(75 * MiB)
    assert background_threshold(meminfo, _vm(10, hard_bytes=100 * MiB)) == pytest.approx(50 * MiB)
    # a cgroup whose dirtyable memory is half the machine's: half the threshold; a larger one changes nothing
    assert background_threshold(meminfo, _vm(10), room=750 * MiB) == pytest.approx(75 * MiB)
    assert background_threshold(meminfo, _vm(10, fixed=64 * MiB), room=750 * MiB) == pytest.approx(32 * MiB)
    assert background_threshold(meminfo, _vm(10), room=3000 * MiB) == pytest.approx(150 * MiB)


def test_the_budget_is_half_the_threshold_less_what_is_dirty_already(tmp_path):
    none = tmp_path / "none"  # no cgroup hierarchy
    proc = _proc(tmp_path / "proc", _meminfo(1000, 300, 200, dirty_kb=10 * 1024, writeback_kb=5 * 1024))
    assert dirty_budget(proc=proc, cgroup=none) == 75 * MiB - 15 * MiB
    assert dirty_budget(share=1.0, proc=proc, cgroup=none) == 150 * MiB - 15 * MiB
    # the kernel's settings as /proc/sys/vm has them
    assert dirty_budget(proc=_proc(tmp_path / "r5", _meminfo(1000, 300, 200), ratio=5), cgroup=none) == int(37.5 * MiB)
    fixed = _proc(tmp_path / "fixed", _meminfo(1000, 300, 200), fixed=64 * MiB)
    assert dirty_budget(proc=fixed, cgroup=none) == 32 * MiB
    throttled = _proc(tmp_path / "hard", _meminfo(1000, 300, 200), hard_bytes=40 * MiB)
    assert dirty_budget(proc=throttled, cgroup=none) == 10 * MiB  # half of half the throttling threshold
    crowded = _proc(tmp_path / "crowded", _meminfo(1000, 300, 200, dirty_kb=100 * 1024))
    assert dirty_budget(proc=crowded, cgroup=none) == 0  # more dirty than half the threshold: nothing left


def _cgroup(root, path: str, files: dict[str, int | str]):
    here = root / path
    here.mkdir(parents=True, exist_ok=True)
    for name, value in files.items():
        (here / name).write_text(f"{value}\n")
    return here


def test_a_cgroup_v2_limit_takes_the_least_room_of_the_cgroup_and_its_parents(tmp_path):
    root = tmp_path / "cgroup"
    stat = f"anon 123\nfile {900 * MiB}\nactive_file {60 * MiB}\ninactive_file {40 * MiB}\nshmem {800 * MiB}"
    # 200 MiB of room in the cgroup, 74 MiB in its parent (the least); the root has no limit
    _cgroup(root, "a/b", {"memory.stat": stat, "memory.max": 600 * MiB, "memory.current": 400 * MiB})
    _cgroup(root, "a", {"memory.max": 1024 * MiB, "memory.high": "max", "memory.current": 950 * MiB})
    _cgroup(root, "", {"memory.stat": "file 0"})
    proc = _proc(tmp_path / "proc", _meminfo(1000, 300, 200), cgroup="12:memory:/x\n0::/a/b\n")
    room = (100 + 74) * MiB  # the cgroup's file cache (active and inactive, not shmem) and the least room
    assert dirty_budget(proc=proc, cgroup=root) == int(0.5 * 150 * MiB * room / (1500 * MiB))
    unlimited = _proc(tmp_path / "proc2", _meminfo(1000, 300, 200), cgroup="0::/\n")
    assert dirty_budget(proc=unlimited, cgroup=root) == 75 * MiB  # the root: no limit to apply


def test_memory_high_limits_a_cgroup_too_and_a_level_without_a_limit_is_passed_over(tmp_path):
    root = tmp_path / "cgroup"
    stat = f"active_file {50 * MiB}\ninactive_file 0"
    _cgroup(
        root, "c", {"memory.stat": stat, "memory.max": "max", "memory.high": 300 * MiB, "memory.current": 200 * MiB}
    )
    proc = _proc(tmp_path / "proc", _meminfo(1000, 300, 200), cgroup="0::/c\n")
    room = (50 + 100) * MiB
    assert dirty_budget(proc=proc, cgroup=root) == int(0.5 * 150 * MiB * room / (1500 * MiB))
    (root / "c" / "memory.high").write_text("max\n")  # no limit at all: the machine's budget
    assert dirty_budget(proc=proc, cgroup=root) == 75 * MiB
    (root / "c" / "memory.high").write_text(f"{300 * MiB}\n")
    (root / "c" / "memory.current").unlink()  # a level that cannot be read: passed over, not a failure
    assert dirty_budget(proc=proc, cgroup=root) == 75 * MiB


def test_where_proc_does_not_say_the_budget_is_the_fallback(tmp_path):
    none = tmp_path / "none"
    assert dirty_budget(proc=tmp_path / "missing", cgroup=none) == FALLBACK_BYTES
    broken = _proc(tmp_path / "proc", "MemTotal: 1 kB\n")  # no MemFree
    assert dirty_budget(proc=broken, cgroup=none) == FALLBACK_BYTES
    garbled = _proc(tmp_path / "garbled", _meminfo(1000, 300, 200))
    (garbled / "sys" / "vm" / "dirty_ratio").write_text("twenty\n")
    assert dirty_budget(proc=garbled, cgroup=none) == FALLBACK_BYTES
    # a cgroup's memory.stat that cannot be parsed: no cgroup limit, the machine's budget
    root = tmp_path / "cgroup"
    _cgroup(root, "d", {"memory.stat": "active_file \nfile", "memory.max": 10 * MiB, "memory.current": 0})
    proc = _proc(tmp_path / "proc3", _meminfo(1000, 300, 200), cgroup="0::/d\n")
    assert dirty_budget(proc=proc, cgroup=root) == 75 * MiB


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux /proc")
def test_this_machines_budget_is_under_half_its_memory():
    with open("/proc/sys/vm/dirty_background_bytes") as fh:
        if int(fh.read()):
            pytest.skip("vm.dirty_background_bytes is set: the threshold is not a share of the memory")
    with open("/proc/meminfo") as fh:
        total = int(next(line for line in fh if line.startswith("MemTotal:")).split()[1]) * 1024
    assert 0 <= dirty_budget() <= total / 2
