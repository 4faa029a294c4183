"""OpenFOAM cases read straight from the case directory (issue 14)."""

from __future__ import annotations

import pickle
import shutil

import numpy as np
import pytest

pytest.importorskip("foamlib")
pytest.importorskip("scipy")

from cfd_cases import block_mesh, linear_p, linear_u, write_case, write_polymesh  # noqa: E402

import flowseq  # noqa: E402
from flowseq import Grid  # noqa: E402
from flowseq.errors import FlowseqError, FlowseqWarning  # noqa: E402
from flowseq.io.detect import detect  # noqa: E402
from flowseq.io.foam import FoamFrames, cell_centres  # noqa: E402

#: a sheared block: cell centres are the sheared lattice centres, known exactly
SHEAR = (np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.0]]), np.array([0.1, 0.0, 0.0]))
TIMES = {"0.1": 0.1, "0.2": 0.2, "0.35": 0.35}
#: a grid well inside the sheared block's cell centres
INNER = Grid([0.35, 0.2, 0.15], [0.95, 0.8, 0.85], (6, 6, 7))


def _fields(centres):
    out = {"0": {"U": ("uniform", [0.0, 0.0, 0.0]), "p": ("uniform", 1.5)}}
    for name, t in TIMES.items():
        out[name] = {"U": linear_u(centres, t), "p": linear_p(centres, t)}
    return out


@pytest.fixture(scope="module")
def mesh():
    return block_mesh([0, 0, 0], [1, 1, 1], (6, 5, 4), affine=SHEAR)


@pytest.fixture(scope="module", params=["ascii", "binary"])
def case(request, mesh, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"case_{request.param}")
    return write_case(root, mesh, _fields(mesh[4]), binary=request.param == "binary")


def test_a_case_is_detected_by_its_control_dict(case, tmp_path):
    assert detect(case) == "foam"
    assert detect(tmp_path) == "text"  # a plain folder is not a case


def test_cell_centres_match_the_mesh_geometry(case, mesh):
    frames = FoamFrames(case)
    np.testing.assert_allclose(frames.points(), mesh[4], atol=1e-14)
    np.testing.assert_array_equal(frames.times, [0.0, 0.1, 0.2, 0.35])


def test_cell_centre_of_a_frustum_is_its_centroid():
    # one cell: a square frustum (bottom 1 x 1, top 0.5 x 0.5, height 1); centroid height (A1 + 2 sqrt(A1 A2) + 3 A2)
    # / (4 (A1 + sqrt(A1 A2) + A2)) = 2.75 / 7 above the bottom
    pts, faces, owner, neighbour, _, _ = block_mesh([0, 0, 0], [1, 1, 1], (1, 1, 1))
    top = pts[:, 2] == 1
    pts[top, :2] = 0.5 + 0.5 * (pts[top, :2] - 0.5)
    offsets = np.concatenate([[0], np.cumsum([len(f) for f in faces])])
    c = cell_centres(pts, offsets, np.concatenate(faces), owner, neighbour)
    np.testing.assert_allclose(c[0], [0.5, 0.5, 2.75 / 7], rtol=1e-14)


def test_read_field_takes_the_latest_time_and_is_exact_for_a_linear_field(case):
    ds = flowseq.read_field(case, grid=INNER)
    np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), linear_u(INNER.center_points(), 0.35), atol=1e-12)
    np.testing.assert_allclose(ds["p"].values.ravel(), linear_p(INNER.center_points(), 0.35), atol=1e-12)
    assert ds.attrs["time"] == 0.35


def test_read_field_at_a_given_time_and_uniform_values(case):
    ds = flowseq.read_field(case, grid=INNER, time=0.1)
    np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), linear_u(INNER.center_points(), 0.1), atol=1e-12)
    zero = flowseq.read_field(case, grid=INNER, time=0)
    assert np.all(zero["U_fluid"].values == 0)
    np.testing.assert_allclose(zero["p"].values, 1.5, rtol=1e-14)
    with pytest.raises(FlowseqError, match=r"no frame at time=0.5; its times are 0, 0.1, 0.2, 0.35"):
        flowseq.read_field(case, grid=INNER, time=0.5)


def test_read_field_needs_a_grid(case):
    with pytest.raises(FlowseqError, match=r"needs the grid its points go onto"):
        flowseq.read_field(case)


def test_open_sequence_skips_the_initial_condition_and_blends(case):
    seq = flowseq.open_sequence(case, grid=INNER)
    np.testing.assert_array_equal(seq.times, [0.1, 0.2, 0.35])
    assert set(seq.variables) == {"U_fluid", "p"}
    f = seq.at(0.3)
    np.testing.assert_allclose(f["U_fluid"].values.reshape(-1, 3), linear_u(INNER.center_points(), 0.3), atol=1e-12)
    back = pickle.loads(pickle.dumps(seq))
    np.testing.assert_array_equal(back.times, seq.times)


def test_open_sequence_times_window(case):
    seq = flowseq.open_sequence(case, grid=INNER, times=(0.0, 0.2))
    np.testing.assert_array_equal(seq.times, [0.0, 0.1, 0.2])
    with pytest.raises(FlowseqError, match=r"no frame within times=\(1.0, 2.0\)"):
        flowseq.open_sequence(case, grid=INNER, times=(1.0, 2.0))


def test_the_mapping_is_built_once_per_sequence(case, monkeypatch):
    from flowseq.io import scatter

    built = []
    real = scatter.PointMap.__init__

    def counting(self, *a, **k):
        built.append(1)
        real(self, *a, **k)

    monkeypatch.setattr(scatter.PointMap, "__init__", counting)
    seq = flowseq.open_sequence(case, grid=INNER, prefetch=False)
    for i in range(len(seq)):
        seq.frame(i)
    assert len(built) == 1


def test_same_result_as_the_exported_text_files(case, tmp_path):
    # the bin mapping is the DEM engine's regular_mesh no: same as reading the cell centres from text
    frames = FoamFrames(case)
    pts = frames.points()
    vals = frames.read(3)
    txt = tmp_path / "U.txt"
    rows = np.column_stack([pts, vals["U_fluid"]])
    np.savetxt(txt, rows, header="x y z U_x U_y U_z", comments="", fmt="%.17g")
    grid = Grid([0.3, 0.0, 0.0], [1.3, 1.1, 1.0], (8, 5, 5))  # some cells empty (filled), some points outside
    with pytest.warns(FlowseqWarning, match="outside the grid"):
        ref = flowseq.read_field(txt, grid=grid, regular_mesh=False)
    with pytest.warns(FlowseqWarning, match="outside the grid"):
        got = flowseq.read_field(case, grid=grid, mapping="bin")
    np.testing.assert_allclose(got["U_fluid"].values, ref["U_fluid"].values, rtol=1e-13, atol=1e-13)


def test_cells_outside_the_hull_take_the_nearest_value_with_a_warning(case):
    big = Grid([-1, -1, -1], [3, 3, 3], (4, 4, 4))
    with pytest.warns(FlowseqWarning, match=r"\d+ of 64 grid cells lie outside the convex hull of the 120 mesh points"):
        ds = flowseq.read_field(case, grid=big)
    frames = FoamFrames(case)
    from scipy.spatial import ConvexHull, cKDTree

    q = big.center_points()
    hull = ConvexHull(frames.points())
    out = (q @ hull.equations[:, :3].T + hull.equations[:, 3] > 1e-12).any(axis=1)
    assert 0 < out.sum() < 64
    _, near = cKDTree(frames.points()).query(q[out])
    np.testing.assert_array_equal(ds["p"].values.ravel()[out], frames.read(3)["p"][near])
    np.testing.assert_allclose(ds["p"].values.ravel()[~out], linear_p(q[~out], 0.35), atol=1e-12)
    with pytest.raises(FlowseqError, match=r"outside the convex hull.*outside='nearest'"):
        flowseq.read_field(case, grid=big, outside="error")


def test_a_one_cell_thick_case_maps_in_the_plane(tmp_path):
    mesh = block_mesh([0, 0, 0], [1, 1, 0.1], (8, 6, 1))
    c = mesh[4]
    case = write_case(tmp_path / "flat", mesh, {"1": {"U": linear_u(c, 0.0)}})
    # a grid one cell thick, centred off the mesh's plane: mapped in the plane
    grid = Grid([0.2, 0.2, -1.0], [0.8, 0.8, 1.0], (6, 6, 1))
    ds = flowseq.read_field(case, grid=grid)
    q = grid.center_points()
    q[:, 2] = 0.05
    np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), linear_u(q), atol=1e-12)
    # several cells along the flat axis: each layer the same
    grid3 = Grid([0.2, 0.2, 0.0], [0.8, 0.8, 0.1], (6, 6, 3))
    u3 = flowseq.read_field(case, grid=grid3)["U_fluid"].values
    np.testing.assert_allclose(u3[:, :, 0], u3[:, :, 2])


def test_a_decomposed_case_is_read_without_reconstruction(tmp_path, mesh):
    root = tmp_path / "dec"
    left = block_mesh([0, 0, 0], [0.5, 1, 1], (3, 5, 4), affine=SHEAR)
    right = block_mesh([0.5, 0, 0], [1, 1, 1], (3, 5, 4), affine=SHEAR)
    write_case(root, left, {}, binary=False)  # system/ and a (unused) root mesh
    shutil.rmtree(root / "constant")
    (root / "0").mkdir()
    for k, part in enumerate((left, right)):
        write_case(root / f"processor{k}", part, _fields(part[4]), binary=k == 1)
        shutil.rmtree(root / f"processor{k}" / "system")
    frames = FoamFrames(root)
    assert frames.decomposed and len(frames.points()) == 120
    ds = flowseq.read_field(root, grid=INNER)
    np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), linear_u(INNER.center_points(), 0.35), atol=1e-12)


def test_a_case_without_mesh_or_times_is_refused(tmp_path, mesh):
    root = write_case(tmp_path / "c", mesh, {})
    with pytest.raises(FlowseqError, match=r"has no time directory"):
        flowseq.read_field(root, grid=INNER)
    write_polymesh(root, mesh)
    (root / "0.5").mkdir()
    (root / "0.5" / "U").write_text("FoamFile { class volVectorField; }\ninternalField uniform (1 2 3;\n")
    with pytest.raises(FlowseqError, match=r"0.5/U: cannot read the OpenFOAM field"):
        flowseq.read_field(root, grid=INNER)
