"""How a drag travels to dask tasks: plain pickling, unpickled once per process.

A :class:`~flowseq.DragForce` pickles itself (its constructor arguments; a
:class:`~flowseq.FlowSequence` field as its opener and options), so it needs
no recipe to reach a worker.  Reopening a sequence for every chunk would
still cost an opening and a cold frame cache per task, so a drag travels in
a :class:`Shipment`: its pickled bytes and a token.  A process builds the
drag of a token once and keeps it (:data:`HELD`, a few at most), whatever
the number of tasks and graphs that carry it.

With a ``dask.distributed`` client, :func:`on_cluster` scatters the shipment to
every worker once per client and drag and keeps the Future as long as the
drag lives, so the workers keep their copy (and its frame cache) across
calls at other times.  With dask's local schedulers the shipment goes in the
graph; in the process that made it, it is the drag itself.
"""

from __future__ import annotations

import pickle
import threading
import uuid
import weakref
from collections import Counter, OrderedDict
from collections.abc import Callable
from typing import TYPE_CHECKING

from ..errors import FlowseqError

if TYPE_CHECKING:  # pragma: no cover
    import distributed

    from ..force import DragForce

__all__ = ["Shipment", "shipment_of", "on_cluster", "landed", "HELD"]

#: drags a process keeps built at once (least recently used dropped first)
HELD_MAX = 4


class _Held:
    """Drags built in this process from shipments, by token (least recently used dropped, its sequence closed)."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.built: Counter[str] = Counter()  # how often each token was built here
        self._items: OrderedDict[str, object] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, token: str, make: Callable[[], object]):
        with self._lock:
            if token in self._items:
                self._items.move_to_end(token)
                return self._items[token]
            obj = make()  # rare (once per process and drag): building under the lock keeps one copy
            self.built[token] += 1
            self._items[token] = obj
            while len(self._items) > self.capacity:
                _close(self._items.popitem(last=False)[1])
            return obj

    def tokens(self) -> list[str]:
        """The tokens held now."""
        with self._lock:
            return list(self._items)

    def clear(self) -> None:
        """Drop (and close) every drag held."""
        with self._lock:
            while self._items:
                _close(self._items.popitem()[1])


def _close(drag) -> None:
    """Close the sequence of a drag this process built (its prefetch thread, its files)."""
    close = getattr(getattr(drag, "source", None), "close", None)
    if callable(close):
        try:
            close()
        except Exception:  # pragma: no cover - closing is best effort
            pass


#: the drags this process built from shipments
HELD = _Held(HELD_MAX)


def _checked(drag, factory):
    if not (callable(getattr(drag, "compute", None)) and callable(getattr(drag, "fluid_velocity", None))):
        raise FlowseqError(
            f"the drag factory {factory!r} returned {type(drag).__name__}; it must return a "
            "flowseq.DragForce (an object with .compute and .fluid_velocity)"
        )
    return drag


class Shipment:
    """A drag (or a zero-argument factory of one) on its way to dask tasks.

    Parameters
    ----------
    obj : DragForce or callable
        The drag, or a picklable zero-argument callable returning one (run
        once per process).
    factory : bool
        Whether ``obj`` is a factory.
    token : str, optional
        Identity of the drag: shipments of one token share the built drag
        in a process (default: a new one).

    Notes
    -----
    Pickled, a shipment is ``pickle.dumps(obj)`` and the token (the bytes
    are made once per shipment).  :meth:`drag` gives the drag: the original
    in the process that made the shipment, else the one built from the bytes
    (once per process and token).
    """

    def __init__(self, obj: object, *, factory: bool = False, token: str | None = None) -> None:
        self._obj = obj  # None where the shipment was unpickled: the bytes hold it
        self.factory = bool(factory)
        self.token = token or uuid.uuid4().hex
        self._blob: bytes | None = None
        self._ticket: _Ticket | None = None  # where the scattered copies of a drag's shipment are kept

    def drag(self) -> DragForce:
        """The drag in this process."""
        if self._obj is not None and not self.factory:
            return self._obj
        return HELD.get(self.token, self._build)

    def _build(self):
        obj = self._obj if self._obj is not None else pickle.loads(self._blob)
        return _checked(obj(), obj) if self.factory else obj

    def __reduce__(self):
        if self._blob is None:
            self._blob = pickle.dumps(self._obj, protocol=pickle.HIGHEST_PROTOCOL)
        return (_arrive, (self.token, self._blob, self.factory))

    def __dask_tokenize__(self):
        return ("flowseq.Shipment", self.token)

    def __repr__(self) -> str:
        what = "factory" if self.factory else "drag"
        return f"<flowseq Shipment of a {what}, token {self.token[:8]}>"


def _arrive(token: str, blob: bytes, factory: bool) -> Shipment:
    """A shipment unpickled: the drag is built from ``blob`` when first asked for."""
    shipment = Shipment(None, factory=factory, token=token)
    shipment._blob = blob
    return shipment


class _Ticket:
    """A drag's token and its shipments scattered to clients (kept as long as the drag lives)."""

    def __init__(self):
        self.token = uuid.uuid4().hex
        self.futures: dict = {}  # client id -> Future


_TICKETS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def shipment_of(drag: DragForce | Shipment | Callable[[], DragForce]) -> Shipment:
    """The :class:`Shipment` of a drag (its token is the same on every call) or of a factory (a new token).

    Raises
    ------
    FlowseqError
        ``drag`` is neither a drag (an object with ``.compute``) nor callable.
    """
    if callable(getattr(drag, "compute", None)):
        try:
            with _LOCK:
                ticket = _TICKETS.get(drag)
                if ticket is None:
                    ticket = _TICKETS[drag] = _Ticket()
        except TypeError:  # a drag-like object that cannot be weakly referenced: a new token each call
            return Shipment(drag)
        shipment = Shipment(drag, token=ticket.token)
        shipment._ticket = ticket
        return shipment
    if callable(drag):
        return Shipment(drag, factory=True)
    raise FlowseqError(
        f"drag must be a flowseq.DragForce or a zero-argument callable returning a DragForce, got {type(drag).__name__}"
    )


def on_cluster(shipment: Shipment, client: distributed.Client) -> distributed.Future:
    """``shipment`` broadcast to every worker of ``client``: once per client and drag, once per call for a factory.

    The Future of a drag's shipment is kept as long as the drag lives, so the
    workers keep their copy (and its frame cache) for later calls.
    """
    ticket = shipment._ticket
    if ticket is None:
        return client.scatter(shipment, broadcast=True, hash=False)
    with _LOCK:
        fut = ticket.futures.get(client.id)
        if fut is None or fut.status != "finished":
            fut = client.scatter(shipment, broadcast=True, hash=False)
            ticket.futures[client.id] = fut
        return fut


def landed(item: object) -> object:
    """The drag a task received (a :class:`Shipment`, as a graph argument or a scattered value)."""
    return item.drag() if isinstance(item, Shipment) else item
