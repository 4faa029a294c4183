"""Time arithmetic of sequences: wrap, bracketing, linear and cubic weights (flowseq.time_interp)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowseq.errors import FlowseqError, SequenceError, TimeRangeError
from flowseq.time_interp import (
    Extrapolation,
    TimeAxis,
    check_option,
    cubic_weights,
    hermite_weights,
    resolve_period,
    wrap_time,
)


def blend(axis: TimeAxis, values, t) -> float:
    """Weighted sum of per-frame scalar values at time t."""
    return sum(w * values[f] for f, w in axis.terms(t))


# -- wrap ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "t, expected",
    [
        pytest.param(0.5, 0.5, id="inside"),
        pytest.param(2.5, 0.5, id="one-period-on"),
        pytest.param(-1.5, 0.5, id="negative"),
        pytest.param(-2.0, 0.0, id="negative-multiple"),
        pytest.param(1.75, 1.75, id="just-below-end"),
    ],
)
def test_wrap_time_by_hand(t, expected):
    assert wrap_time(t, 0.0, 2.0) == pytest.approx(expected, abs=1e-15)


def test_wrap_time_multiples_of_period_are_t0_exactly():
    t0, period = 0.3, 0.1
    for k in [-7, -1, 1, 3, 10, 12345, 10**6]:
        assert wrap_time(t0 + k * period, t0, period) == t0


def test_wrap_time_huge_t_keeps_the_phase():
    # 10^6 periods on: the phase is kept to the rounding of t itself
    t0, period = 0.0, 0.7
    t = 1e6 * period + 0.25
    assert wrap_time(t, t0, period) == pytest.approx(0.25, abs=1e-9)
    assert t0 <= wrap_time(-t, t0, period) < t0 + period


# -- period --------------------------------------------------------------------
def test_resolve_period_order_of_precedence():
    times = np.array([0.0, 1.0, 2.0])
    assert resolve_period(times, False, None) is None
    assert resolve_period(times, True, None) == 2.0
    assert resolve_period(times, True, None, file_period=3.0) == 3.0
    assert resolve_period(times, True, 4.0, file_period=3.0) == 4.0


def test_resolve_period_errors():
    times = np.array([0.0, 1.0, 2.0])
    with pytest.raises(SequenceError, match=r"period 1.5 \(from period=\) is shorter than the 2 the frames"):
        resolve_period(times, True, 1.5)
    with pytest.raises(SequenceError, match=r"from the 'period' line of seq.txt\) is shorter"):
        resolve_period(times, True, None, file_period=1.0, source="seq.txt")
    with pytest.raises(SequenceError, match="must be a positive finite number"):
        resolve_period(times, True, -1.0)
    with pytest.raises(FlowseqError, match="period=3.0 was given but periodic=False"):
        resolve_period(times, False, 3.0)
    with pytest.raises(SequenceError, match="single frame time .* pass period="):
        resolve_period(np.array([1.0]), True, None)


def test_option_validator_lists_choices():
    assert check_option("extrapolation", "hold", Extrapolation) == "hold"
    with pytest.raises(FlowseqError, match=r"extrapolation='clamp' is not a valid choice; use one of 'error', 'hold'"):
        check_option("extrapolation", "clamp", Extrapolation)
    with pytest.raises(
        FlowseqError, match=r"time_interpolation='spline' is not a valid choice; use one of 'linear', 'cubic'"
    ):
        TimeAxis([0.0, 1.0], method="spline")


def test_axis_rejects_bad_times():
    with pytest.raises(
        SequenceError, match=r"strictly increasing: frame 2 \(t=1\) does not come after frame 1 \(t=1\)"
    ):
        TimeAxis([0.0, 1.0, 1.0])
    with pytest.raises(SequenceError, match="at least one frame"):
        TimeAxis([])


# -- linear ----------------------------------------------------------------------
def test_linear_weights_by_hand():
    ax = TimeAxis([0.0, 1.0, 3.0])
    assert ax.terms(0.25) == [(0, 0.75), (1, 0.25)]
    assert ax.terms(2.5) == [(1, 0.25), (2, 0.75)]


def test_linear_exact_frame_times_give_one_frame():
    ax = TimeAxis([0.0, 0.1, 0.2, 0.3])
    for k, t in enumerate([0.0, 0.1, 0.2, 0.3]):
        assert ax.terms(t) == [(k, 1.0)]
    # 0.1 + 0.2 is not 0.3 in float64: still frame 3, not out of range
    assert ax.terms(0.1 + 0.2) == [(3, 1.0)]


def test_error_and_hold():
    ax = TimeAxis([1.0, 2.0], extrapolation="error")
    with pytest.raises(TimeRangeError, match=r"time 2.5 is outside the range the sequence covers, 1 to 2"):
        ax.terms(2.5)
    with pytest.raises(TimeRangeError, match=r"time 0 is outside .*extrapolation='hold'"):
        ax.terms(0.0)
    hold = TimeAxis([1.0, 2.0], extrapolation="hold")
    assert hold.terms(2.5) == [(1, 1.0)]
    assert hold.terms(-100.0) == [(0, 1.0)]


def test_time_none_is_an_error():
    with pytest.raises(
        SequenceError, match=r"a transient sequence needs a time: pass time=<simulation time> \(got time=None\)"
    ):
        TimeAxis([0.0, 1.0]).terms(None)
    with pytest.raises(TimeRangeError, match="time must be finite"):
        TimeAxis([0.0, 1.0]).terms(float("nan"))


# -- periodic --------------------------------------------------------------------
def test_periodic_default_period_last_frame_closes():
    # frames 0..3 at 0,1,2,3; default period 3: frame 3 is frame 0 again
    ax = TimeAxis([0.0, 1.0, 2.0, 3.0], period=3.0)
    values = [10.0, 20.0, 40.0, 10.0]
    assert ax.terms(3.0) == [(0, 1.0)]
    assert ax.terms(6.0) == [(0, 1.0)]
    assert blend(ax, values, 2.5) == pytest.approx(25.0)
    assert blend(ax, values, 2.5 - 3.0) == pytest.approx(25.0)  # negative time
    assert blend(ax, values, 2.5 + 3e6) == pytest.approx(25.0, rel=1e-6)
    # just below the period end: no spurious out-of-range, blends into frame 3
    assert blend(ax, values, 3.0 - 1e-7) == pytest.approx(10.0 + 30.0 * 1e-7, rel=1e-9)


def test_periodic_explicit_longer_period_adds_virtual_closing_frame():
    # frames at 0, 1, 2; period 4: over (2, 4) frame 2 blends into frame 0
    ax = TimeAxis([0.0, 1.0, 2.0], period=4.0)
    values = [0.0, 10.0, 30.0]
    assert ax.closing == "virtual"
    assert ax.terms(3.0) == [(2, 0.5), (0, 0.5)]
    assert blend(ax, values, 2.5) == pytest.approx(30.0 * 0.75)
    assert blend(ax, values, 3.5 + 4 * 17) == pytest.approx(30.0 * 0.25)
    assert blend(ax, values, -0.5) == pytest.approx(30.0 * 0.25)
    assert ax.terms(4.0) == [(0, 1.0)]
    assert ax.terms(-4.0 * 1e6) == [(0, 1.0)]


def test_single_frame_sequences():
    assert TimeAxis([2.0], extrapolation="hold").terms(5.0) == [(0, 1.0)]
    assert TimeAxis([2.0]).terms(2.0) == [(0, 1.0)]
    with pytest.raises(TimeRangeError, match="outside"):
        TimeAxis([2.0]).terms(2.5)
    assert TimeAxis([2.0], period=1.0).terms(7.3) == [(0, pytest.approx(1.0))]


# -- cubic -----------------------------------------------------------------------
UNEVEN = [0.0, 0.3, 1.0, 1.2, 2.0, 3.1]


@pytest.mark.parametrize(
    "times", [pytest.param([0.0, 1.0, 2.0, 3.0, 4.0, 5.0], id="even"), pytest.param(UNEVEN, id="uneven")]
)
@pytest.mark.parametrize(
    "coeffs", [pytest.param((2.0, -1.5, 0.0), id="linear"), pytest.param((1.0, 0.5, -0.7), id="quadratic")]
)
def test_cubic_reproduces_linear_and_quadratic_fields(times, coeffs, rng):
    a, b, c = coeffs
    f = lambda t: a + b * t + c * t * t  # noqa: E731
    ax = TimeAxis(times, method="cubic")
    values = [f(t) for t in times]
    for t in rng.uniform(times[0], times[-1], 200):
        assert blend(ax, values, t) == pytest.approx(f(t), abs=1e-12)


def test_cubic_exact_at_frame_times():
    ax = TimeAxis(UNEVEN, method="cubic")
    for k, t in enumerate(UNEVEN):
        assert ax.terms(t) == [(k, 1.0)]


def test_cubic_uses_four_frames_inside_three_at_ends():
    ax = TimeAxis(UNEVEN, method="cubic")
    assert [f for f, _ in ax.terms(1.1)] == [1, 2, 3, 4]
    assert [f for f, _ in ax.terms(0.1)] == [0, 1, 2]
    assert [f for f, _ in ax.terms(3.0)] == [3, 4, 5]
    two = TimeAxis([0.0, 1.0], method="cubic")
    assert two.terms(0.25) == [(0, 0.75), (1, 0.25)]


def test_hermite_weights_uniform_are_catmull_rom():
    # the classic Catmull-Rom weights at s = 1/2: (-1, 9, 9, -1)/16
    w = hermite_weights(0.5, (-1.0, 0.0, 1.0, 2.0))
    assert w == pytest.approx((-1 / 16, 9 / 16, 9 / 16, -1 / 16), abs=1e-15)
    assert sum(cubic_weights(0.3, (None, 0.0, 1.0, 2.5))) == pytest.approx(1.0)


def test_cubic_is_third_order_on_smooth_data():
    f = np.sin
    errs = []
    for n in (16, 32, 64):
        times = np.linspace(0.0, 2.0, n + 1)
        ax = TimeAxis(times, method="cubic")
        ts = np.linspace(0.5, 1.5, 101)
        errs.append(max(abs(blend(ax, f(times), t) - f(t)) for t in ts))
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    # tangents from a parabola are O(h^2) accurate, so the cubic is O(h^3)
    assert min(orders) > 2.8


def _periodic_signal(t):
    return np.sin(2 * np.pi * t / 4.0) + 0.3 * np.cos(4 * np.pi * t / 4.0)


@pytest.mark.parametrize(
    "times, period",
    [
        pytest.param(np.linspace(0.0, 4.0, 9), None, id="last-frame-closes"),
        pytest.param(np.array([0.0, 0.5, 1.3, 2.0, 2.6, 3.3]), 4.0, id="virtual-closing-uneven"),
    ],
)
def test_cubic_periodic_wrap_is_continuous_in_value_and_slope(times, period):
    p = period if period is not None else times[-1] - times[0]
    ax = TimeAxis(times, p, method="cubic")
    values = _periodic_signal(times)
    eps = 1e-6
    t0 = times[0]
    # value across the wrap
    left = blend(ax, values, t0 + p - eps)
    right = blend(ax, values, t0 + p + eps)
    assert left == pytest.approx(right, abs=1e-4)
    assert blend(ax, values, t0 + p) == values[0]
    # first derivative from both sides of the wrap
    h = 1e-5
    d_left = (blend(ax, values, t0 + p - h) - blend(ax, values, t0 + p - 2 * h)) / h
    d_right = (blend(ax, values, t0 + p + 2 * h) - blend(ax, values, t0 + p + h)) / h
    assert d_left == pytest.approx(d_right, rel=1e-3, abs=1e-3)
    # and the derivative is a reasonable one (the slope of the data's period)
    assert np.sign(d_left) == np.sign(np.gradient(_periodic_signal(np.array([p - 0.01, p, p + 0.01])), 0.01)[1])


def test_cubic_periodic_uses_neighbours_across_the_wrap():
    times = np.linspace(0.0, 4.0, 9)  # period 4, frame 8 == frame 0
    ax = TimeAxis(times, 4.0, method="cubic")
    assert [f for f, _ in ax.terms(0.1)] == [7, 0, 1, 2]
    assert [f for f, _ in ax.terms(3.9)] == [6, 7, 8, 1]
    # virtual closing frame at t = 4 (frame 0 again), next node t = 5 (frame 1)
    virt = TimeAxis([0.0, 1.0, 2.0], 4.0, method="cubic")
    values = [3.0, -1.0, 2.0]
    w = hermite_weights(3.5, (1.0, 2.0, 4.0, 5.0))
    expected = w[0] * values[1] + w[1] * values[2] + w[2] * values[0] + w[3] * values[1]
    assert blend(virt, values, 3.5) == pytest.approx(expected, abs=1e-14)
    assert blend(virt, values, 3.5 - 4.0 * 1000) == pytest.approx(expected, abs=1e-9)


# -- the blend kernel ----------------------------------------------------------------
@pytest.mark.parametrize("k", [2, 3, 4])
def test_blend_kernel_serial_and_parallel_are_one_body(k):
    from flowseq.kernels.blend import blend_flat_parallel, blend_flat_serial

    # one body compiled twice (kernels._jit.twins), under two names: numba caches by name, not by options
    assert blend_flat_serial.py_func.__code__ is blend_flat_parallel.py_func.__code__
    assert blend_flat_serial.py_func.__qualname__ != blend_flat_parallel.py_func.__qualname__
    assert blend_flat_parallel.targetoptions.get("parallel") and not blend_flat_serial.targetoptions.get("parallel")
    rng = np.random.default_rng(k)
    arrays = [rng.normal(size=1000) for _ in range(4)]
    w = np.zeros(4)
    w[:k] = rng.uniform(-1.0, 2.0, k)
    expected = w[0] * arrays[0] + w[1] * arrays[1]
    for j in range(2, k):
        expected = expected + w[j] * arrays[j]
    for kernel in (blend_flat_serial, blend_flat_parallel):
        out = np.empty(1000)
        kernel(out, *arrays, w, k)
        np.testing.assert_array_equal(out, expected)
