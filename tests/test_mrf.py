"""Rotating regions (MRF, SPEC §6) through the public API, against answers known by hand.

The grid is the unit cube in 10 x 10 x 10 cells (centres 0.05 .. 0.95): a
field linear in x, y, z is reproduced exactly by trilinear interpolation
between the centres, so every expected value below is a hand formula.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import flowseq
from flowseq import MRF, Block, Cone, Cylinder, DragForce, FlowseqError, FlowseqWarning, Grid, SchillerNaumann, Sphere
from flowseq.errors import RegionError
from flowseq.kernels._jit import PARALLEL_MIN

NU = 2e-4
RHO = 1000.0
BOX = Block(0, 1, 0, 1, 0, 1)
GRID = Grid((0, 0, 0), (1, 1, 1), (10, 10, 10))
AX = {"x": 0, "y": 1, "z": 2}
#: (axis, p, q): the cross axes in right-handed order, e_p x e_q = e_axis, so a
#: positive quarter turn about +axis takes e_p to e_q (checked by hand:
#: about +z, +x -> +y; about +x, +y -> +z; about +y, +z -> +x)
CYCLIC = [("z", 0, 1), ("x", 1, 2), ("y", 2, 0)]


def field_of(fn, rho=None):
    """A field on GRID with ``U_fluid = fn(x, y, z)`` (each an array over the cells)."""
    x, y, z = np.meshgrid(*GRID.centers(), indexing="ij")
    u = np.stack(fn(x, y, z), axis=-1).astype(np.float64)
    data = {"U_fluid": u}
    if rho is not None:
        data["rho_fluid"] = rho(x, y, z)
    return flowseq.make_field(GRID, data)


def drag_with(field, mrf=None, **kw):
    return DragForce(field, SchillerNaumann(NU, RHO), region=BOX, mrf=mrf, **kw)


def points_in_cylinder(rng, n, axis, c1, c2, rmax, lo, hi):
    """``n`` points within ``rmax`` of the axis line (c1, c2 on the cross axes in SPEC §1 order)."""
    k = AX[axis]
    a, b = [i for i in range(3) if i != k]
    r = rmax * np.sqrt(rng.random(n))
    phi = 2 * np.pi * rng.random(n)
    pts = np.empty((n, 3))
    pts[:, a] = c1 + r * np.cos(phi)
    pts[:, b] = c2 + r * np.sin(phi)
    pts[:, k] = lo + (hi - lo) * rng.random(n)
    return pts


def origin_of(axis, c1, c2):
    o = np.zeros(3)
    a, b = [i for i in range(3) if i != AX[axis]]
    o[a], o[b] = c1, c2
    return o


def omega_cross(axis, w, d):
    """``W x d`` with ``W = w e_axis``, written out per axis."""
    d = np.atleast_2d(d)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    zero = np.zeros_like(x)
    if axis == "z":
        return np.column_stack([-w * y, w * x, zero])
    if axis == "x":
        return np.column_stack([zero, -w * z, w * y])
    return np.column_stack([w * z, zero, -w * x])  # axis y: W x d = w (z, 0, -x)


def schiller_naumann(u, vel, rad):
    """The drag law, written here from its formula: F = 1/2 rho Cd pi r^2 |U| U."""
    rel = u - vel
    speed = np.linalg.norm(rel, axis=1)
    re = speed * 2 * rad / NU
    cd = np.maximum(0.44, 24.0 / re * (1.0 + 0.15 * re**0.687))
    return (0.5 * RHO * cd * np.pi * rad**2 * speed)[:, None] * rel


# -- the rotation itself ----------------------------------------------------------------


@pytest.mark.parametrize("axis", ["x", "y", "z"])
@pytest.mark.parametrize("t", [0.0, 0.3, 1.7, -2.2])
def test_solid_body_rotation_is_invariant(rng, axis, t):
    """u = W x (x - o) stored as absolute velocity is the same field at any angle."""
    c1, c2, w = 0.5, 0.5, 2.5
    o = origin_of(axis, c1, c2)
    field = field_of(
        lambda x, y, z: tuple(
            omega_cross(axis, w, np.column_stack([x.ravel(), y.ravel(), z.ravel()]) - o).T.reshape((3,) + x.shape)
        )
    )
    cyl = Cylinder(axis, c1, c2, 0.4, 0.0, 1.0)
    pts = points_in_cylinder(rng, 200, axis, c1, c2, 0.4, 0.05, 0.95)  # rotated radius <= 0.4: stays within the centres
    got = drag_with(field, MRF(cyl, w)).fluid_velocity(pts, time=t)
    np.testing.assert_allclose(got, omega_cross(axis, w, pts - o), rtol=0, atol=1e-13)


@pytest.mark.parametrize("axis,p,q", CYCLIC, ids=[c[0] for c in CYCLIC])
@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["w>0", "w<0"])
def test_quarter_turn_of_a_jet(rng, axis, p, q, sign):
    """A jet along +e_p, varying across it, seen a quarter turn later is along sign*e_q.

    Field: u_p = 1 + 2 (x_p - o_p), u_axis = 0.3 x_axis.  After w t = sign*pi/2
    the position maps by x'_p - o_p = sign (x_q - o_q), so the jet is
    u_q = sign (1 + 2 sign (x_q - o_q)), u_p = 0, u_axis unchanged.
    """
    k = AX[axis]
    c1, c2 = 0.45, 0.55
    o = origin_of(axis, c1, c2)

    def fn(*xyz):
        u = [np.zeros_like(xyz[0]) for _ in range(3)]
        u[p] = 1.0 + 2.0 * (xyz[p] - o[p])
        u[k] = 0.3 * xyz[k]
        return tuple(u)

    w = sign * 4.0
    t = (math.pi / 2) / 4.0  # |w| t = pi/2
    cyl = Cylinder(axis, c1, c2, 0.35, 0.0, 1.0)
    pts = points_in_cylinder(rng, 100, axis, c1, c2, 0.35, 0.05, 0.95)
    got = drag_with(field_of(fn), MRF(cyl, w)).fluid_velocity(pts, time=t)
    want = np.zeros_like(pts)
    want[:, q] = sign * (1.0 + 2.0 * sign * (pts[:, q] - o[q]))
    want[:, k] = 0.3 * pts[:, k]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


def test_general_angle_against_hand_rotation_matrix(rng):
    """At w t = 30 degrees about z: u = R(30) u_field(R(-30)(x - o) + o), matrices written out."""
    o = np.array([0.5, 0.5, 0.0])
    field = field_of(lambda x, y, z: (1.0 + x, 2.0 * y - z, 0.5 + z))
    th = math.radians(30.0)
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    pts = points_in_cylinder(rng, 50, "z", 0.5, 0.5, 0.4, 0.05, 0.95)
    xm = (pts - o) @ rot  # rows times R = R^T applied = R(-30)
    xm += o
    uf = np.column_stack([1.0 + xm[:, 0], 2.0 * xm[:, 1] - xm[:, 2], 0.5 + xm[:, 2]])
    got = drag_with(field, MRF(Cylinder("z", 0.5, 0.5, 0.4, 0, 1), th / 2.0)).fluid_velocity(pts, time=2.0)
    np.testing.assert_allclose(got, uf @ rot.T, rtol=0, atol=1e-13)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_relative_velocity_adds_exactly_the_frame_velocity(rng, axis):
    c1, c2, w, t = 0.4, 0.6, -3.0, 0.21
    o = origin_of(axis, c1, c2)
    cyl = Cylinder(axis, c1, c2, 0.3, 0.0, 1.0)
    pts = points_in_cylinder(rng, 100, axis, c1, c2, 0.3, 0.0, 1.0)
    # a still fluid relative to the rotor turns with it: exactly W x (x - o)
    still = field_of(lambda x, y, z: (0 * x, 0 * x, 0 * x))
    got = drag_with(still, MRF(cyl, w, velocity="relative")).fluid_velocity(pts, time=t)
    np.testing.assert_allclose(got, omega_cross(axis, w, pts - o), rtol=0, atol=1e-15)
    # on any field, relative minus absolute is W x (x - o)
    jet = field_of(lambda x, y, z: (1 + x, 2 - y, 3 * z))
    rel = drag_with(jet, MRF(cyl, w, velocity="relative")).fluid_velocity(pts, time=t)
    ab = drag_with(jet, MRF(cyl, w)).fluid_velocity(pts, time=t)
    np.testing.assert_allclose(rel - ab, omega_cross(axis, w, pts - o), rtol=0, atol=1e-14)


def test_outside_the_region_is_unaffected_bit_for_bit(rng):
    field = flowseq.make_field(GRID, {"U_fluid": rng.normal(size=GRID.shape + (3,))})
    cyl = Cylinder("z", 0.5, 0.5, 0.25, 0.2, 0.8)
    pts = rng.random((3000, 3))
    out = ~cyl.contains(pts)
    assert 1000 < out.sum() < 2900
    vel = rng.normal(size=pts.shape)
    rad = 1e-3 * (0.5 + rng.random(len(pts)))
    plain, rot = drag_with(field), drag_with(field, MRF(cyl, 7.0))
    u0, u1 = plain.fluid_velocity(pts), rot.fluid_velocity(pts, time=0.9)
    assert np.array_equal(u0[out], u1[out])
    assert not np.allclose(u0[~out], u1[~out])
    f0, f1 = plain.compute(pts, vel, rad), rot.compute(pts, vel, rad, time=0.9)
    assert np.array_equal(f0[out], f1[out])


def test_cone_radius_varies_along_the_axis():
    """Cone radius 0.1 + 0.3 z: a point 0.2 from the axis is outside at z = 0.2 (r 0.16), inside at z = 0.8 (r 0.34)."""
    field = field_of(lambda x, y, z: (1.0 + 2.0 * (x - 0.5), 0 * x, 0 * x))
    cone = Cone("z", 0.5, 0.5, 0.1, 0.4, 0.0, 1.0)
    pts = np.array([[0.5, 0.7, 0.2], [0.5, 0.7, 0.8]])
    got = drag_with(field, MRF(cone, 1.0)).fluid_velocity(pts, time=math.pi / 2)
    np.testing.assert_allclose(got[0], [1.0, 0.0, 0.0], atol=1e-14)  # outside: the field as it is (x = 0.5)
    np.testing.assert_allclose(got[1], [0.0, 1.0 + 2.0 * 0.2, 0.0], atol=1e-14)  # inside: jet along +y


def test_density_is_only_position_mapped():
    """rho = 1000 + 100 (x - 0.5); a quarter turn about z samples it at x' - 0.5 = y - 0.5."""
    field = field_of(lambda x, y, z: (0 * x, 0 * x, 0 * x), rho=lambda x, y, z: 1000.0 + 100.0 * (x - 0.5))
    pts = np.array([[0.5, 0.8, 0.5], [0.3, 0.4, 0.5], [0.05, 0.05, 0.5]])
    drag = drag_with(field, MRF(Cylinder("z", 0.5, 0.5, 0.4, 0, 1), 2.0), use_density_field=True)
    got = drag.fluid_density(pts, time=math.pi / 4)
    np.testing.assert_allclose(got, [1000 + 100 * 0.3, 1000 + 100 * -0.1, 1000 + 100 * -0.45], atol=1e-12)


# -- drag ---------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [100, PARALLEL_MIN + 100], ids=["serial", "parallel"])
def test_drag_force_uses_the_rotated_velocity(rng, n):
    field = field_of(lambda x, y, z: (1.0 + 2.0 * (x - 0.5), 0 * x, 0.3 * z))
    pts = points_in_cylinder(rng, n, "z", 0.5, 0.5, 0.35, 0.05, 0.95)
    vel = 0.2 * rng.normal(size=pts.shape)
    rad = 1e-3 * (0.5 + rng.random(len(pts)))
    drag = drag_with(field, MRF(Cylinder("z", 0.5, 0.5, 0.4, 0, 1), 2.0))
    u = np.column_stack([np.zeros(len(pts)), 1.0 + 2.0 * (pts[:, 1] - 0.5), 0.3 * pts[:, 2]])  # jet turned to +y
    got = drag.compute(pts, vel, rad, time=math.pi / 4)
    want = schiller_naumann(u, vel, rad)
    # cos(pi/2) is 6e-17, not 0: a component with |U_x| ~ 1e-4 carries that absolute rounding
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_several_non_overlapping_mrfs(rng):
    """Two rotors side by side; a quarter turn in one, half a turn in the other, still fluid between."""
    field = field_of(lambda x, y, z: (1.0 + 2.0 * (x - 0.5), 0 * x, 0 * x))
    left = MRF(Cylinder("z", 0.25, 0.5, 0.2, 0, 1), 1.0)
    right = MRF(Cylinder("z", 0.75, 0.5, 0.2, 0, 1), 2.0)
    t = math.pi / 2
    a = points_in_cylinder(rng, 40, "z", 0.25, 0.5, 0.19, 0.1, 0.9)
    b = points_in_cylinder(rng, 40, "z", 0.75, 0.5, 0.19, 0.1, 0.9)
    mid = np.array([[0.5, 0.1, 0.5], [0.5, 0.9, 0.3]])
    pts = np.vstack([a, b, mid])
    order = rng.permutation(len(pts))  # interleaved: the kernel switches between the rotors' frames
    got = np.empty_like(pts)
    got[order] = drag_with(field, [left, right]).fluid_velocity(pts[order], time=t)
    # left, quarter turn about (0.25, 0.5): x' - 0.25 = y - 0.5, jet 1 + 2 (x' - 0.5) along +y
    wa = np.column_stack([0 * a[:, 0], 1.0 + 2.0 * (0.25 + (a[:, 1] - 0.5) - 0.5), 0 * a[:, 0]])
    # right, half turn about (0.75, 0.5): x' = 1.5 - x, jet reversed
    wb = np.column_stack([-(1.0 + 2.0 * (1.5 - b[:, 0] - 0.5)), 0 * b[:, 0], 0 * b[:, 0]])
    wm = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    np.testing.assert_allclose(got, np.vstack([wa, wb, wm]), rtol=0, atol=1e-13)


def test_mrf_combined_with_a_periodic_sequence(tmp_path, rng):
    """Blend first (periodic wrap of the time), then rotate by the true, unwrapped angle.

    Frames at t = 0 and 0.5, period 1: t = 1.25 wraps to 0.25, halfway between
    them, so the blend is 0.5 F0 + 0.5 F1 = (2 - 0.25 (x - 0.5), 0, 0); the rotor
    has turned w t = 0.4 pi * 1.25 = pi/2 (not 0.4 pi * 0.25), so the jet is
    along +y with strength 2 - 0.25 (y - 0.5).
    """
    frames = [
        lambda x, y, z: (1.0 + 0.5 * (x - 0.5), 0 * x, 0 * x),
        lambda x, y, z: (3.0 - 1.0 * (x - 0.5), 0 * x, 0 * x),
    ]
    lines = ["period 1.0"]
    for k, (t, fn) in enumerate(zip([0.0, 0.5], frames)):
        flowseq.write_field(field_of(fn), tmp_path / f"f_{k}.nc")
        lines.append(f"{t} f_{k}.nc")
    (tmp_path / "flow.seq").write_text("\n".join(lines) + "\n")
    seq = flowseq.open_sequence(tmp_path / "flow.seq", periodic=True)
    try:
        drag = drag_with(seq, MRF(Cylinder("z", 0.5, 0.5, 0.4, 0, 1), 0.4 * math.pi))
        pts = points_in_cylinder(rng, 50, "z", 0.5, 0.5, 0.4, 0.05, 0.95)
        got = drag.fluid_velocity(pts, time=1.25)
    finally:
        seq.close()
    want = np.column_stack([0 * pts[:, 0], 2.0 - 0.25 * (pts[:, 1] - 0.5), 0 * pts[:, 0]])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_from_script_gives_the_same_result(tmp_path, rng):
    field = field_of(lambda x, y, z: (1.0 + 2.0 * (x - 0.5), 0 * x, 0.3 * z))
    flowseq.write_field(field, tmp_path / "u.txt")
    script = tmp_path / "in.dem"
    script.write_text(
        "region box block 0 1 0 1 0 1 units box\n"
        "region rotor cylinder z 0.5 0.5 0.4 0 1 units box\n"
        "fix drag all dragforce/field Schiller_Naumann fluid_viscosity 0.0002 fluid_density 1000 region box &\n"
        "    binsize 0.1 file u.txt interpolateRun yes MRF_region rotor MRF_angular_velocity 2\n"
    )
    from_script = flowseq.from_script(script)["drag"]
    direct = drag_with(field, MRF(Cylinder("z", 0.5, 0.5, 0.4, 0, 1), 2.0))
    pts = points_in_cylinder(rng, 100, "z", 0.5, 0.5, 0.35, 0.05, 0.95)
    vel = 0.2 * rng.normal(size=pts.shape)
    rad = np.full(len(pts), 1e-3)
    t = math.pi / 4
    u = np.column_stack([np.zeros(len(pts)), 1.0 + 2.0 * (pts[:, 1] - 0.5), 0.3 * pts[:, 2]])
    np.testing.assert_allclose(from_script.fluid_velocity(pts, time=t), u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        from_script.compute(pts, vel, rad, time=t), direct.compute(pts, vel, rad, time=t), rtol=1e-12, atol=0
    )


# -- validation: errors and warnings ----------------------------------------------------------


@pytest.mark.parametrize(
    "region,style",
    [(Block(0, 1, 0, 1, 0, 1), "block"), (Sphere(0.5, 0.5, 0.5, 0.2), "sphere"), ("fan", "str")],
    ids=["block", "sphere", "str"],
)
def test_mrf_region_must_be_cylinder_or_cone(region, style):
    with pytest.raises(
        RegionError, match=rf"an MRF region must be a Cylinder or Cone \(its axis is the rotation axis\), got a {style}"
    ):
        MRF(region, 1.0)


def test_mrf_argument_errors():
    cyl = Cylinder("z", 0.5, 0.5, 0.3, 0, 1)
    with pytest.raises(RegionError, match=r"MRF angular_velocity must be a number \[rad/time\], got 'fast'"):
        MRF(cyl, "fast")
    with pytest.raises(RegionError, match=r"MRF angular_velocity must be finite, got inf"):
        MRF(cyl, math.inf)
    with pytest.raises(RegionError, match=r"MRF velocity must be one of 'absolute', 'relative', got 'lab'"):
        MRF(cyl, 1.0, velocity="lab")


def test_drag_force_mrf_argument_errors():
    field = field_of(lambda x, y, z: (1 + 0 * x, 0 * x, 0 * x))
    with pytest.raises(FlowseqError, match=r"mrf must be a flowseq.MRF or a list of them, got int; make one with"):
        drag_with(field, [MRF(Cylinder("z", 0.5, 0.5, 0.3, 0, 1), 1.0), 3])
    drag = drag_with(field, MRF(Cylinder("z", 0.5, 0.5, 0.3, 0, 1), 1.0))
    with pytest.raises(FlowseqError, match=r"an MRF region rotates with time: pass time=\.\.\. to compute\(\)"):
        drag.fluid_velocity(np.array([[0.5, 0.5, 0.5]]))


def test_overlapping_mrfs_are_an_error():
    field = field_of(lambda x, y, z: (1 + 0 * x, 0 * x, 0 * x))
    a = MRF(Cylinder("z", 0.3, 0.5, 0.2, 0, 1), 1.0)
    b = MRF(Cone("z", 0.6, 0.5, 0.05, 0.25, 0, 1), -1.0)  # reaches x = 0.45 near z = 0.7..1
    with pytest.raises(
        RegionError,
        match=r"MRF regions 0 \(Cylinder\('z', 0\.3, .*\) and 1 \(Cone\(.*\)\) overlap, e\.g\. at "
        r"\(.*\); give non-overlapping rotating regions",
    ):
        drag_with(field, [a, b])


def test_touching_mrfs_are_not_an_overlap():
    """Stacked on one axis (sharing the face z = 0.5) and side by side (tangent at x = 0.5)."""
    field = field_of(lambda x, y, z: (1 + 0 * x, 0 * x, 0 * x))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        drag_with(
            field, [MRF(Cylinder("z", 0.5, 0.5, 0.3, 0, 0.5), 1.0), MRF(Cylinder("z", 0.5, 0.5, 0.3, 0.5, 1), -2.0)]
        )
        drag_with(field, [MRF(Cylinder("z", 0.3, 0.5, 0.2, 0, 1), 1.0), MRF(Cylinder("z", 0.7, 0.5, 0.2, 0, 1), 1.0)])


def test_region_beyond_the_grid_warns_once_at_construction(rng):
    field = field_of(lambda x, y, z: (1.0 + 2.0 * (x - 0.5), 0 * x, 0 * x))
    big = MRF(Cylinder("z", 0.5, 0.5, 0.6, 0, 1), 1.0)
    with pytest.warns(
        FlowseqWarning,
        match=r"part of the MRF region Cylinder\('z', 0\.5, 0\.5, 0\.6, 0\.0, 1\.0\) lies outside "
        r"the field's grid .*: particles there get no field",
    ):
        drag = drag_with(field, big)
    pts = points_in_cylinder(rng, 20, "z", 0.5, 0.5, 0.3, 0.05, 0.95)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # validated once: no warning per call
        got = drag.fluid_velocity(pts, time=math.pi / 2)
    np.testing.assert_allclose(got[:, 1], 1.0 + 2.0 * (pts[:, 1] - 0.5), atol=1e-13)
