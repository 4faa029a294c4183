"""Time in a transient sequence: the periodic wrap, bracketing, and blend weights.

Everything here is pure arithmetic; no file is touched.  A :class:`TimeAxis`
turns a time ``t`` into a short list of ``(frame index, weight)`` terms whose
weighted sum of frames is the field at ``t`` (SPEC §4):

* ``"linear"`` — ``(1 - w) F_k + w F_k+1`` with ``w = (t - t_k)/(t_k+1 - t_k)``;
  one term (weight exactly 1) at a frame time;
* ``"cubic"`` — a cubic Hermite through the four frames around ``t`` whose
  tangents are the derivatives of the quadratic through three neighbouring
  frames (a non-uniform Catmull–Rom spline); exact at frame times,
  reproduces any field quadratic in time for any spacing, C1 in time, and
  falls back to the quadratic through three frames (or the linear blend of
  two) at the ends of a non-periodic sequence.

Periodic sequences are unrolled onto a ring of *nodes*: with the default
period ``t_last - t_0`` the last frame is the same state as the first, so the
ring holds frames ``0 .. n-2`` and frame ``n-1`` closes it; with a longer
period a virtual closing node at ``t_0 + period`` (frame 0 again) follows the
last frame.  Time is wrapped as ``t_0 + (t - t_0) mod period`` in float64
(:func:`wrap_time`), exact for any ``t``.

:func:`blend_arrays` applies such terms to whole frames (one pass, the numba
kernel of :mod:`flowseq.kernels.blend`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .errors import FlowseqError, SequenceError, TimeRangeError, as_number, check_option
from .kernels.blend import blend_flat

__all__ = [
    "Extrapolation",
    "TimeInterpolation",
    "wrap_time",
    "linear_weights",
    "cubic_weights",
    "hermite_weights",
    "quadratic_weights",
    "resolve_period",
    "TimeAxis",
    "blend_arrays",
]

#: what to do with a time outside a non-periodic sequence
Extrapolation = Literal["error", "hold"]
#: how frames are blended in time
TimeInterpolation = Literal["linear", "cubic"]

#: relative tolerance (of the smallest frame spacing) within which a time is
#: taken to be a frame time, and by which the covered range is widened
TIME_RTOL = 1e-9

_EPS = np.finfo(np.float64).eps


def wrap_time(t: float, t0: float, period: float) -> float:
    """``t0 + (t - t0) mod period`` in float64, in ``[t0, t0 + period)``.

    Parameters
    ----------
    t : float
        Any time [time], negative or far beyond the first period.
    t0 : float
        Start of the period [time].
    period : float
        Period [time], positive.

    Returns
    -------
    float
        The wrapped time.  A time within rounding of ``t0 + k * period``
        (``k`` any integer) gives ``t0`` exactly.

    Notes
    -----
    ``math.fmod`` is exact in floating point, so the only error is that of
    ``t - t0`` itself, at most a few ulp of ``max(|t|, |t0|)``; remainders
    within that (plus ``1e-12 * period``) of 0 or of ``period`` are snapped to 0.
    """
    t = float(t)
    r = math.fmod(t - t0, period)
    if r < 0.0:
        r += period
    tol = max(1e-12 * period, 8.0 * _EPS * max(abs(t), abs(t0), period))
    if r <= tol or period - r <= tol:
        return float(t0)
    return t0 + r


def linear_weights(t: float, ta: float, tb: float, derivative: bool = False) -> tuple[float, float]:
    """Weights ``(1 - w, w)`` of the frames at ``ta`` and ``tb`` at time ``t``.

    With ``derivative`` the weights of the time derivative of the blend,
    ``(-1/h, 1/h)`` [1/time], ``h = tb - ta``.

    Notes
    -----
    ``w = (t - ta) / (tb - ta)``.
    """
    if derivative:
        return -1.0 / (tb - ta), 1.0 / (tb - ta)
    w = (t - ta) / (tb - ta)
    return 1.0 - w, w


def quadratic_weights(t: float, nodes: Sequence[float], derivative: bool = False) -> tuple[float, float, float]:
    """Lagrange weights of the quadratic through three nodes at time ``t`` (of its time derivative with ``derivative``)."""
    t0, t1, t2 = nodes
    if derivative:
        return (
            ((t - t1) + (t - t2)) / ((t0 - t1) * (t0 - t2)),
            ((t - t0) + (t - t2)) / ((t1 - t0) * (t1 - t2)),
            ((t - t0) + (t - t1)) / ((t2 - t0) * (t2 - t1)),
        )
    return (
        (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2)),
        (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2)),
        (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1)),
    )


def _tangent_weights(tm: float, t: float, tp: float) -> tuple[float, float, float]:
    """Weights on ``F(tm), F(t), F(tp)`` of the derivative at ``t`` of their quadratic."""
    h0 = t - tm
    h1 = tp - t
    return -h1 / (h0 * (h0 + h1)), (h1 - h0) / (h0 * h1), h0 / (h1 * (h0 + h1))


def hermite_weights(t: float, nodes: Sequence[float], derivative: bool = False) -> tuple[float, float, float, float]:
    """Weights on four frames of the non-uniform Catmull–Rom cubic at ``t``.

    Parameters
    ----------
    t : float
        Time in ``[nodes[1], nodes[2]]`` [time].
    nodes : 4 floats
        Strictly increasing times ``t_{k-1}, t_k, t_{k+1}, t_{k+2}``.
    derivative : bool
        Give the weights of the cubic's time derivative instead [1/time]
        (the basis functions below differentiated, divided by ``h``; they sum to 0).

    Notes
    -----
    With ``h = t_{k+1} - t_k`` and ``s = (t - t_k)/h`` the cubic Hermite is

    ``F = h00(s) F_k + h10(s) h m_k + h01(s) F_{k+1} + h11(s) h m_{k+1}``,

    ``h00 = 2s^3 - 3s^2 + 1``, ``h10 = s^3 - 2s^2 + s``, ``h01 = -2s^3 + 3s^2``,
    ``h11 = s^3 - s^2``.  The tangent ``m_k`` is the derivative at ``t_k`` of the
    parabola through ``t_{k-1}, t_k, t_{k+1}`` (for even spacing
    ``(F_{k+1} - F_{k-1}) / 2h``, the classic Catmull–Rom tangent).  Both
    tangents are then exact for a field quadratic in time, so the cubic
    reproduces it exactly whatever the spacing; the weights sum to 1.

    References
    ----------
    E. Catmull and R. Rom, "A class of local interpolating splines", in
    Computer Aided Geometric Design, Academic Press, 1974, pp. 317-326.
    """
    tm, ta, tb, tp = (float(v) for v in nodes)
    h = tb - ta
    s = (t - ta) / h
    s2 = s * s
    s3 = s2 * s
    if derivative:  # d/dt = (1/h) d/ds of the basis
        h00 = (6 * s2 - 6 * s) / h
        h10 = (3 * s2 - 4 * s + 1) / h
        h01 = (-6 * s2 + 6 * s) / h
        h11 = (3 * s2 - 2 * s) / h
    else:
        h00 = 2 * s3 - 3 * s2 + 1
        h10 = s3 - 2 * s2 + s
        h01 = -2 * s3 + 3 * s2
        h11 = s3 - s2
    a0, a1, a2 = _tangent_weights(tm, ta, tb)  # m_k on F_{k-1}, F_k, F_{k+1}
    b0, b1, b2 = _tangent_weights(ta, tb, tp)  # m_{k+1} on F_k, F_{k+1}, F_{k+2}
    return (
        h10 * h * a0,
        h00 + h10 * h * a1 + h11 * h * b0,
        h01 + h10 * h * a2 + h11 * h * b1,
        h11 * h * b2,
    )


def cubic_weights(
    t: float, nodes: Sequence[float | None], derivative: bool = False
) -> tuple[float, float, float, float]:
    """Weights of the cubic at ``t`` on the four ``nodes``; a missing end node is ``None``.

    With both outer nodes present this is :func:`hermite_weights`; with one
    missing (the end of a non-periodic sequence) it is the quadratic through
    the three nodes there (its weight 0 on the missing node); with both
    missing, the linear blend of the middle two.  ``derivative`` gives the
    weights of the time derivative of the same curve.
    """
    tm, ta, tb, tp = nodes
    if tm is not None and tp is not None:
        return hermite_weights(t, (tm, ta, tb, tp), derivative)
    if tm is None and tp is not None:
        w = quadratic_weights(t, (ta, tb, tp), derivative)
        return 0.0, w[0], w[1], w[2]
    if tm is not None and tp is None:
        w = quadratic_weights(t, (tm, ta, tb), derivative)
        return w[0], w[1], w[2], 0.0
    wa, wb = linear_weights(t, ta, tb, derivative)
    return 0.0, wa, wb, 0.0


def resolve_period(
    times: np.ndarray,
    periodic: bool,
    period: float | None,
    file_period: float | None = None,
    source: str = "the sequence",
) -> float | None:
    """The period of a sequence: ``period``, else the file's, else ``t_last - t_0``.

    Returns ``None`` for a non-periodic sequence.  A period shorter than the
    span of the frames is an error.
    """
    if not periodic:
        if period is not None:
            raise FlowseqError(f"period={period!r} was given but periodic=False; pass periodic=True to use it")
        return None
    t0, t1 = float(times[0]), float(times[-1])
    span = t1 - t0
    if period is not None:
        p, origin = period, "period="
    elif file_period is not None:
        p, origin = file_period, f"the 'period' line of {source}"
    else:
        p, origin = span, "t_last - t_0"
    try:
        p = float(p)
    except (TypeError, ValueError):
        raise FlowseqError(f"period must be a number, got {period!r}") from None
    if not math.isfinite(p) or p <= 0:
        if origin == "t_last - t_0":
            raise SequenceError(
                f"{source} has a single frame time ({t0:g}), so the default period t_last - t_0 is 0; "
                "pass period= (the time after which the flow repeats)"
            )
        raise SequenceError(f"period {p!r} (from {origin}) must be a positive finite number")
    tol = TIME_RTOL * max(span, p)
    if p < span - tol:
        raise SequenceError(
            f"period {p:g} (from {origin}) is shorter than the {span:g} the frames of {source} span "
            f"({t0:g} to {t1:g}); the period must be at least t_last - t_0"
        )
    if abs(p - span) <= tol:
        p = span
    return p


class TimeAxis:
    """The frame times of a sequence and the rule that blends them.

    Parameters
    ----------
    times : 1-D array of float
        Strictly increasing frame times [time].
    period : float or None
        The period (from :func:`resolve_period`), ``None`` if not periodic.
    extrapolation : {"error", "hold"}
        Non-periodic: what a time outside ``[t_0, t_last]`` does.
    method : {"linear", "cubic"}
        How frames are blended.
    range_tol : float, optional
        Extra slack [time] on the ends of the covered range (e.g. for times
        stored as float32).
    """

    def __init__(
        self,
        times: ArrayLike,
        period: float | None = None,
        *,
        extrapolation: Extrapolation = "error",
        method: TimeInterpolation = "linear",
        range_tol: float = 0.0,
    ):
        t = np.array(times, dtype=np.float64).ravel()
        if t.size == 0:
            raise SequenceError("a sequence needs at least one frame")
        if not np.all(np.isfinite(t)):
            raise SequenceError("frame times must be finite")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            k = int(np.nonzero(np.diff(t) <= 0)[0][0])
            raise SequenceError(
                f"frame times must be strictly increasing: frame {k + 1} (t={t[k + 1]:g}) "
                f"does not come after frame {k} (t={t[k]:g})"
            )
        t.flags.writeable = False
        self.times = t
        self.period = None if period is None else float(period)
        self.extrapolation = check_option("extrapolation", extrapolation, Extrapolation)
        self.method = check_option("time_interpolation", method, TimeInterpolation)
        n = t.size
        span = t[-1] - t[0]
        if self.period is not None:
            if abs(self.period - span) <= TIME_RTOL * max(span, self.period):
                self.period = float(span)
            elif self.period < span:
                raise SequenceError(f"period {self.period:g} is shorter than the span {span:g} of the frames")
        steps = np.diff(t)
        scale = steps.min() if n > 1 else (self.period or 1.0)
        if self.period is not None:
            scale = min(scale, self.period)
        self.tol = TIME_RTOL * scale
        self.range_tol = max(float(range_tol), self.tol)
        # ring of nodes for a periodic sequence
        if self.period is not None:
            self._closing = "last" if self.period == span else "virtual"
            self._m = n - 1 if self._closing == "last" else n
            self._ring = t[: self._m]
        else:
            self._closing = None
            self._m = n
            self._ring = t

    # -- nodes -----------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.times.size

    @property
    def closing(self) -> str | None:
        """``"last"`` (last frame closes the period), ``"virtual"`` or ``None``."""
        return self._closing

    def node(self, j: int) -> tuple[float, int] | None:
        """``(time, frame)`` of node ``j`` of the unrolled sequence, ``None`` past an end."""
        if self.period is None:
            if 0 <= j < self._m:
                return float(self.times[j]), j
            return None
        m = self._m
        q, r = divmod(j, m)
        time = float(self._ring[r]) + q * self.period
        frame = r
        if r == 0 and q >= 1 and self._closing == "last":
            frame = self.n_frames - 1
            if q == 1:
                time = float(self.times[-1])
        return time, frame

    # -- the wrap and the range ------------------------------------------
    def locate(self, t: float) -> float:
        """The time actually used for ``t``: wrapped (periodic), checked or held (not).

        Raises
        ------
        TimeRangeError
            Non-periodic, ``extrapolation="error"``, ``t`` outside the frames.
        """
        if t is None:
            raise SequenceError("a transient sequence needs a time: pass time=<simulation time> (got time=None)")
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise FlowseqError(f"time must be a number, got {t!r}") from None
        if not math.isfinite(t):
            raise TimeRangeError(f"time must be finite, got {t!r}")
        t0, t1 = float(self.times[0]), float(self.times[-1])
        if self.period is not None:
            return wrap_time(t, t0, self.period)
        if t < t0 - self.range_tol or t > t1 + self.range_tol:
            if self.extrapolation == "hold":
                return t0 if t < t0 else t1
            raise TimeRangeError(
                f"time {t:g} is outside the range the sequence covers, {t0:g} to {t1:g}; "
                "pass extrapolation='hold' to use the nearest end frame, or periodic=True"
            )
        return min(max(t, t0), t1)

    def interval(self, tw: float) -> tuple[int, float]:
        """Node ``k`` with ``node_k <= tw < node_k+1`` and the fraction ``s`` in it.

        ``s`` is exactly 0 when ``tw`` is within the tolerance of node ``k``.
        """
        ring = self._ring
        m = self._m
        if self.period is None and m == 1:
            return 0, 0.0
        k = int(np.searchsorted(ring, tw, side="right")) - 1
        k = max(k, 0)
        if self.period is None:
            k = min(k, m - 2)
        ta, _ = self.node(k)
        tb, _ = self.node(k + 1)
        if abs(tw - ta) <= self.tol:
            return k, 0.0
        if abs(tb - tw) <= self.tol:
            if self.period is not None and k + 1 == m:
                return 0, 0.0  # t_0 + period is frame 0, exactly
            return k + 1, 0.0
        return k, (tw - ta) / (tb - ta)

    # -- blend terms -------------------------------------------------------
    def terms(self, t: float, method: TimeInterpolation | None = None) -> list[tuple[int, float]]:
        """``[(frame, weight), ...]`` whose weighted sum of frames is the field at ``t``.

        One term (weight exactly 1.0) at a frame time; otherwise 2 (linear) or
        up to 4 (cubic) terms, in time order, frames merged where the ring of a
        short periodic sequence repeats one.
        """
        method = self.method if method is None else check_option("time_interpolation", method, TimeInterpolation)
        tw = self.locate(t)
        k, s = self.interval(tw)
        if s == 0.0:
            return [(self.node(k)[1], 1.0)]
        ta, fa = self.node(k)
        tb, fb = self.node(k + 1)
        if method == "linear":
            wa, wb = linear_weights(tw, ta, tb)
            return _merge([(fa, wa), (fb, wb)])
        prev = self.node(k - 1)
        nxt = self.node(k + 2)
        wm, wa, wb, wp = cubic_weights(tw, (None if prev is None else prev[0], ta, tb, None if nxt is None else nxt[0]))
        out = []
        if prev is not None:
            out.append((prev[1], wm))
        out += [(fa, wa), (fb, wb)]
        if nxt is not None:
            out.append((nxt[1], wp))
        return _merge([(f, w) for f, w in out if w != 0.0])

    def rate_terms(self, t: float, method: TimeInterpolation | None = None) -> list[tuple[int, float, float]]:
        """``[(frame, weight, rate), ...]``: the blend at ``t`` and the weights of its time derivative.

        The weights are those of :meth:`terms` (a frame time gives weight
        exactly 1 on its frame, the others 0); the rates [1/time] are the
        derivatives of the same weights in time, so ``sum rate_k F_k`` is
        ``dF/dt`` of the blended field, consistent with the method and the
        periodic wrap (which shifts time, so it leaves rates unchanged).  They
        sum to 0.  At a frame time the linear blend has a kink: the rate is
        that of the interval starting there (ending there, at the last frame
        of a non-periodic sequence).  A single frame, or a time held at an end
        (``extrapolation="hold"``), has rate 0.
        """
        method = self.method if method is None else check_option("time_interpolation", method, TimeInterpolation)
        tw = self.locate(t)
        k, s = self.interval(tw)
        held = self.period is None and not (
            self.times[0] - self.range_tol <= float(t) <= self.times[-1] + self.range_tol
        )
        if held or (self.period is None and self._m == 1):
            return [(self.node(k)[1], 1.0, 0.0)]
        if s == 0.0:  # at a frame time: evaluate exactly there, on the interval starting (or ending) there
            last = self.period is None and k == self._m - 1
            tw = self.node(k)[0]
            if last:
                k -= 1
        ta, fa = self.node(k)
        tb, fb = self.node(k + 1)
        if method == "linear":
            nodes = list(zip((fa, fb), linear_weights(tw, ta, tb), linear_weights(tw, ta, tb, True)))
        else:
            prev = self.node(k - 1)
            nxt = self.node(k + 2)
            times = (None if prev is None else prev[0], ta, tb, None if nxt is None else nxt[0])
            frames = (None if prev is None else prev[1], fa, fb, None if nxt is None else nxt[1])
            nodes = [
                (f, w, r)
                for f, w, r in zip(frames, cubic_weights(tw, times), cubic_weights(tw, times, True))
                if f is not None
            ]
        seen: dict[int, list[float]] = {}
        for f, w, r in nodes:
            acc = seen.setdefault(f, [0.0, 0.0])
            acc[0] += w
            acc[1] += r
        return [(f, w, r) for f, (w, r) in seen.items() if w != 0.0 or r != 0.0]

    def neighbours(self, t: float, method: TimeInterpolation | None = None) -> tuple[int, int]:
        """Nodes ``(first, last)`` of the unrolled sequence used at ``t`` (for prefetching)."""
        method = self.method if method is None else method
        k, s = self.interval(self.locate(t))
        if s == 0.0:
            lo = hi = k
        else:
            lo, hi = k, k + 1
        if method == "cubic" and s != 0.0:
            lo, hi = lo - 1, hi + 1
        return lo, hi

    def frame_of_node(self, j: int) -> int | None:
        node = self.node(j)
        return None if node is None else node[1]

    def describe(self) -> str:
        t = self.times
        if self.period is None:
            return f"{t.size} frames, t = {t[0]:g} .. {t[-1]:g}, not periodic"
        how = "last frame closes the period" if self._closing == "last" else "virtual closing frame (last -> first)"
        return f"{t.size} frames, t = {t[0]:g} .. {t[-1]:g}, period {self.period:g} ({how})"


def _merge(terms: list[tuple[int, float]]) -> list[tuple[int, float]]:
    """Add up the weights of repeated frames, keeping first-seen order."""
    seen: dict[int, float] = {}
    for f, w in terms:
        seen[f] = seen.get(f, 0.0) + w
    return [(f, w) for f, w in seen.items() if w != 0.0]


# -- blending arrays ---------------------------------------------------------------
def blend_arrays(terms: Sequence[tuple[float, np.ndarray]]) -> np.ndarray:
    """``sum_k w_k a_k`` of equally shaped arrays, in float64 (one pass, parallel on large arrays).

    Parameters
    ----------
    terms : 1 to 4 pairs ``(weight, array)``

    Returns
    -------
    ndarray of float64, C-contiguous, shaped like the arrays.
    """
    if not 1 <= len(terms) <= 4:
        raise FlowseqError(f"a blend takes 1 to 4 frames, got {len(terms)}")
    shape = np.shape(terms[0][1])
    if len(terms) == 1:
        w, a = terms[0]
        return np.multiply(a, w, dtype=np.float64)
    arrays = [np.asarray(a) for _, a in terms]
    for a in arrays:
        if a.shape != shape:
            raise FlowseqError(f"cannot blend frames of shapes {shape} and {a.shape}")
    dtypes = {a.dtype for a in arrays}
    same = len(dtypes) == 1 and next(iter(dtypes)) in (np.dtype(np.float32), np.dtype(np.float64))
    arrays = [np.ascontiguousarray(a, dtype=None if same else np.float64).reshape(-1) for a in arrays]
    k = len(arrays)
    while len(arrays) < 4:
        arrays.append(arrays[0])
    w = np.zeros(4)
    w[:k] = [float(t[0]) for t in terms]
    out = np.empty(arrays[0].size, dtype=np.float64)
    blend_flat(out, arrays, w, k)
    return out.reshape(shape)


def as_time(time: object) -> float | None:
    """``time`` as a finite float (``None`` stays ``None``); a :class:`FlowseqError` otherwise."""
    return None if time is None else as_number("time", time)
