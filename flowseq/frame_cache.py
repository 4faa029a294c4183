"""A bounded cache of loaded frames with a one-thread background prefetch.

A transient sequence never holds more than ``capacity`` frames: the frames a
blend needs (2 linear, 4 cubic) plus one being prefetched.  While a caller
steps through time, :meth:`FrameCache.prefetch` loads the next frame on a
single worker thread (``concurrent.futures``), so that a step never waits on
a file when the compute between frame switches takes longer than a load.

Everything is guarded by one lock; loads run outside it.  A frame being
loaded (in the foreground or background) holds its slot, so the bound
counts frames in flight as well as frames held.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .errors import FlowseqError

__all__ = ["FrameCache", "CacheStats"]

Frame = dict  # name -> np.ndarray


@dataclass
class CacheStats:
    """Counters of a :class:`FrameCache` (they prove laziness in tests)."""

    loads: int = 0  # frames read from their files, foreground and background
    prefetch_loads: int = 0  # of which by the background worker
    hits: int = 0  # requests served from the cache
    prefetch_hits: int = 0  # requests served by a finished or running prefetch
    waits: int = 0  # requests that waited for a load (foreground, or a running prefetch)
    evictions: int = 0
    max_held: int = 0  # most frames held or in flight at once
    loaded: list = field(default_factory=list)  # frame indices in load order (last 10 000)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "loaded"}


class FrameCache:
    """Frames by index, at most ``capacity`` held (or in flight) at a time.

    Parameters
    ----------
    load : callable ``load(i) -> dict[str, np.ndarray]``
        Reads frame ``i``; must be safe to call from a worker thread.
    capacity : int
        Most frames held or in flight at once (>= 1).
    prefetch : bool
        Whether :meth:`prefetch` loads in the background (else it does nothing).
    """

    def __init__(self, load: Callable[[int], Frame], capacity: int, *, prefetch: bool = True):
        try:
            capacity = int(capacity)
        except (TypeError, ValueError):
            raise FlowseqError(f"cache_frames must be a whole number >= 1, got {capacity!r}") from None
        if capacity < 1:
            raise FlowseqError(f"cache_frames must be a whole number >= 1, got {capacity!r}")
        self._load = load
        self.capacity = capacity
        self.prefetch_enabled = bool(prefetch)
        self._frames: OrderedDict[int, Frame] = OrderedDict()  # LRU order, most recent last
        self._inflight: dict[int, Future] = {}
        self._pinned: dict[int, int] = {}
        self._bg_running = False
        self._lock = threading.RLock()
        self._executor: ThreadPoolExecutor | None = None
        self.stats = CacheStats()

    # -- bookkeeping (lock held) -------------------------------------------
    def _occupied(self) -> int:
        return len(self._frames) + len(self._inflight)

    def _note(self) -> None:
        self.stats.max_held = max(self.stats.max_held, self._occupied())

    def _make_room(self, keep: set[int]) -> bool:
        """Evict least recently used frames not in ``keep`` or pinned until one slot is free."""
        while self._occupied() >= self.capacity:
            victim = next((i for i in self._frames if i not in keep and i not in self._pinned), None)
            if victim is None:
                return False
            del self._frames[victim]
            self.stats.evictions += 1
        return True

    def _record_load(self, i: int, background: bool) -> None:
        self.stats.loads += 1
        if background:
            self.stats.prefetch_loads += 1
        if len(self.stats.loaded) < 10_000:
            self.stats.loaded.append(i)

    # -- public ------------------------------------------------------------
    @property
    def held(self) -> list[int]:
        """Indices of the frames held now (not counting loads in flight)."""
        with self._lock:
            return list(self._frames)

    def get_many(self, indices: Iterable[int]) -> dict[int, Frame]:
        """Frames ``indices`` (all held at once on return), loading the missing ones."""
        want = list(dict.fromkeys(int(i) for i in indices))
        keep = set(want)
        out: dict[int, Frame] = {}
        with self._lock:
            for i in want:
                self._pinned[i] = self._pinned.get(i, 0) + 1
        try:
            for i in want:
                out[i] = self._get(i, keep)
        finally:
            with self._lock:
                for i in want:
                    n = self._pinned.pop(i) - 1
                    if n:
                        self._pinned[i] = n
        return out

    def get(self, i: int) -> Frame:
        """Frame ``i``, loading it if needed."""
        return self.get_many([i])[int(i)]

    def _get(self, i: int, keep: set[int]) -> Frame:
        while True:
            with self._lock:
                if i in self._frames:
                    self._frames.move_to_end(i)
                    self.stats.hits += 1
                    return self._frames[i]
                fut = self._inflight.get(i)
                if fut is not None:  # being loaded (by the prefetch or another caller)
                    self.stats.prefetch_hits += 1
                    self.stats.waits += 1
                    owner = False
                elif self._make_room(keep) or not self._inflight:
                    # a free slot; or every frame is pinned by concurrent
                    # callers and nothing is in flight: overrun rather than deadlock
                    fut = Future()
                    self._inflight[i] = fut
                    self.stats.waits += 1
                    self._note()
                    owner = True
                else:  # the slots are busy with loads in flight: wait for one, retry
                    busy = next(iter(self._inflight.values()))
                    fut = None
            if fut is None:
                busy.exception()
                continue
            if not owner:
                try:
                    frame = fut.result()
                finally:
                    fut = None  # a raised exception's traceback holds this frame: no cycle through it
                with self._lock:
                    if i in self._frames:
                        self._frames.move_to_end(i)
                return frame
            try:
                frame = self._load(i)
            except BaseException as exc:
                with self._lock:
                    del self._inflight[i]
                fut.set_exception(exc)
                # this frame must not hold the future: future -> exception -> traceback -> this frame
                # would be a cycle, keeping the frame source (and its open file) until a collection
                fut = None
                raise
            with self._lock:
                del self._inflight[i]
                self._frames[i] = frame
                self._record_load(i, background=False)
                self._note()
            fut.set_result(frame)
            return frame

    def prefetch(self, i: int | None, keep: Iterable[int] = ()) -> bool:
        """Start loading frame ``i`` in the background; ``keep`` are frames not to evict.

        Returns whether a load was started.  Does nothing if prefetching is
        off, the frame is held or in flight, a prefetch is already running,
        or no slot can be freed without evicting ``keep``.
        """
        if i is None or not self.prefetch_enabled:
            return False
        i = int(i)
        keep = {int(k) for k in keep}
        keep.add(i)
        with self._lock:
            if i in self._frames or i in self._inflight or self._bg_running:
                return False
            if not self._make_room(keep):
                return False
            fut: Future = Future()
            self._inflight[i] = fut
            self._bg_running = True
            self._note()
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flowseq-prefetch")
            # the future is not an argument: the work item would hold it, and it the exception
            # whose traceback (through f_back) holds the work item, a cycle keeping the open file
            self._executor.submit(self._background, i)
        return True

    def _background(self, i: int) -> None:
        with self._lock:
            fut = self._inflight[i]
        try:
            frame = self._load(i)
        except BaseException as exc:  # a waiting caller gets it; a later request loads again
            with self._lock:
                self._inflight.pop(i, None)
                self._bg_running = False
            fut.set_exception(exc)
            fut = None  # nor may this frame, which the exception's traceback holds
            return
        with self._lock:
            self._inflight.pop(i, None)
            self._bg_running = False
            self._frames[i] = frame
            self._frames.move_to_end(i, last=False)  # not yet used: first in line for eviction
            self._record_load(i, background=True)
            self._note()
        fut.set_result(frame)

    def wait(self) -> None:
        """Wait for a running background load to finish (tests, benchmarks)."""
        with self._lock:
            futs = list(self._inflight.values())
        for f in futs:
            f.exception()

    def clear(self) -> None:
        """Drop every held frame (a running prefetch is waited for)."""
        self.wait()
        with self._lock:
            self._frames.clear()

    def close(self) -> None:
        """Stop the worker thread and drop every frame."""
        self.clear()
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def nbytes(self) -> int:
        """Bytes held by the cached frames."""
        with self._lock:
            return sum(int(a.nbytes) for fr in self._frames.values() for a in fr.values() if isinstance(a, np.ndarray))
