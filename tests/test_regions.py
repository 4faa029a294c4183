"""Regions: DEM argument order, contains (surface inclusive), bounds."""

from __future__ import annotations

import numpy as np
import pytest

from flowseq import Block, Cone, Cylinder, FlowseqError, Sphere
from flowseq.errors import RegionError


def test_block_contains_and_bounds():
    b = Block(-1, 1, -2, 2, 0, 3)
    lo, hi = b.bounds
    np.testing.assert_array_equal(lo, [-1, -2, 0])
    np.testing.assert_array_equal(hi, [1, 2, 3])
    pts = [[0, 0, 0], [1, 2, 3], [1.0001, 0, 1], [0, -2.0001, 1], [-1, -2, 0]]
    np.testing.assert_array_equal(b.contains(pts), [True, True, False, False, True])


@pytest.mark.parametrize(
    "axis, c1c2, axis_col, cross_cols",
    [
        pytest.param("z", (0.5, -0.5), 2, (0, 1), id="z: c1=x c2=y"),
        pytest.param("x", (0.5, -0.5), 0, (1, 2), id="x: c1=y c2=z"),
        pytest.param("y", (0.5, -0.5), 1, (0, 2), id="y: c1=x c2=z"),
    ],
)
def test_cylinder_axis_conventions(axis, c1c2, axis_col, cross_cols):
    c1, c2 = c1c2
    cyl = Cylinder(axis, c1, c2, 2.0, -1.0, 4.0)
    lo, hi = cyl.bounds
    a, b = cross_cols
    assert (lo[a], hi[a]) == (c1 - 2, c1 + 2)
    assert (lo[b], hi[b]) == (c2 - 2, c2 + 2)
    assert (lo[axis_col], hi[axis_col]) == (-1.0, 4.0)

    def point(s, d1, d2):
        p = np.zeros(3)
        p[axis_col], p[a], p[b] = s, c1 + d1, c2 + d2
        return p

    inside = [point(0, 2.0, 0), point(4.0, 0, -2.0), point(-1.0, 1.4, 1.4)]
    outside = [point(0, 2.0001, 0), point(4.0001, 0, 0), point(0, 1.5, 1.5)]
    assert cyl.contains(inside).all()
    assert not cyl.contains(outside).any()


def test_cone_radius_varies_linearly():
    cone = Cone("z", 0.0, 0.0, 1.0, 3.0, 0.0, 2.0)
    # at z = 1 the radius is 2 (halfway between 1 and 3)
    assert cone.contains([[1.999, 0, 1.0]])[0]
    assert not cone.contains([[2.001, 0, 1.0]])[0]
    # at z = 0 the radius is 1
    assert not cone.contains([[1.5, 0, 0.0]])[0]
    lo, hi = cone.bounds
    np.testing.assert_array_equal(lo, [-3, -3, 0])
    np.testing.assert_array_equal(hi, [3, 3, 2])


def test_sphere():
    s = Sphere(1, 2, 3, 0.5)
    assert s.contains([[1.5, 2, 3], [1, 2, 2.5]]).all()
    assert not s.contains([[1.36, 2.36, 3]])[0]  # sqrt(2)*0.36 = 0.509 > 0.5
    np.testing.assert_array_equal(s.bounds[0], [0.5, 1.5, 2.5])


@pytest.mark.parametrize(
    "make, match",
    [
        pytest.param(lambda: Block(1, 0, 0, 1, 0, 1), "xhi .* must be greater than xlo", id="block"),
        pytest.param(lambda: Cylinder("w", 0, 0, 1, 0, 1), "axis must be one of 'x', 'y', 'z'", id="axis"),
        pytest.param(lambda: Cylinder("z", 0, 0, -1, 0, 1), "radius must be positive", id="radius"),
        pytest.param(lambda: Cone("z", 0, 0, 0, 0, 0, 1), "not both 0", id="cone"),
        pytest.param(lambda: Sphere(0, 0, 0, float("nan")), "radius must be finite", id="nan"),
        pytest.param(lambda: Block("a", 1, 0, 1, 0, 1), "xlo must be a number", id="type"),
    ],
)
def test_region_errors(make, match):
    with pytest.raises(RegionError, match=match):
        make()
    assert issubclass(RegionError, FlowseqError) and issubclass(FlowseqError, ValueError)
