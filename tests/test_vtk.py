"""VTK files and .pvd/.series collections read straight from ParaView-style output (issue 14)."""

from __future__ import annotations

import json

import numpy as np
import pytest

meshio = pytest.importorskip("meshio")
pytest.importorskip("scipy")

from cfd_cases import linear_p, linear_u  # noqa: E402

import flowseq  # noqa: E402
from flowseq import Grid  # noqa: E402
from flowseq.errors import FlowseqError  # noqa: E402
from flowseq.io.detect import detect  # noqa: E402

GRID = Grid([0.2, 0.2, 0.2], [0.8, 0.8, 0.8], (5, 4, 6))
#: written in this (unsorted) order
TIMES = [0.2, 0.0, 0.1]


@pytest.fixture(scope="module")
def points():
    return np.random.default_rng(7).uniform(0, 1, (2000, 3))


def _vtu(path, pts, t, *, cell_data=False):
    if cell_data:  # tetrahedra of the points' Delaunay triangulation; values at the cells' node means
        from scipy.spatial import Delaunay

        tets = Delaunay(pts).simplices
        c = pts[tets].mean(axis=1)
        mesh = meshio.Mesh(pts, [("tetra", tets)], cell_data={"U": [linear_u(c, t)], "rho": [linear_p(c, t)]})
    else:
        cells = [("vertex", np.arange(len(pts))[:, None])]
        mesh = meshio.Mesh(pts, cells, point_data={"U": linear_u(pts, t), "p": linear_p(pts, t)})
    meshio.write(path, mesh)
    return path


@pytest.fixture(scope="module")
def pvd(points, tmp_path_factory):
    d = tmp_path_factory.mktemp("pvd")
    for k, t in enumerate(TIMES):
        _vtu(d / f"run_{k}.vtu", points, t)
    sets = "".join(f'    <DataSet timestep="{t}" group="" part="0" file="run_{k}.vtu"/>\n' for k, t in enumerate(TIMES))
    (d / "run.pvd").write_text(
        f'<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n{sets}  </Collection>\n</VTKFile>\n'
    )
    return d / "run.pvd"


def test_suffixes_are_detected():
    assert [detect(f"a{s}") for s in (".vtu", ".vtk", ".vtr", ".vts", ".vtp", ".pvd", ".series")] == [
        "vtk",
        "vtk",
        "vtk",
        "vtk",
        "vtk",
        "pvd",
        "series",
    ]


def test_vtu_point_data_linear_field_is_exact(points, tmp_path):
    ds = flowseq.read_field(_vtu(tmp_path / "a.vtu", points, 0.3), grid=GRID)
    q = GRID.center_points()
    np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), linear_u(q, 0.3), atol=1e-12)
    np.testing.assert_allclose(ds["p"].values.ravel(), linear_p(q, 0.3), atol=1e-12)


def test_vtu_cell_data_sits_at_the_cell_centres(points, tmp_path):
    ds = flowseq.read_field(_vtu(tmp_path / "c.vtu", points, 0.0, cell_data=True), grid=GRID)
    assert set(ds.data_vars) == {"U_fluid", "rho_fluid"}
    np.testing.assert_allclose(ds["rho_fluid"].values.ravel(), linear_p(GRID.center_points()), atol=1e-12)


def test_legacy_vtk(points, tmp_path):
    path = tmp_path / "a.vtk"
    meshio.write(
        path, meshio.Mesh(points, [("vertex", np.arange(len(points))[:, None])], point_data={"U": linear_u(points)})
    )
    ds = flowseq.read_field(path, grid=GRID)
    np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), linear_u(GRID.center_points()), atol=1e-12)


def test_pvd_with_unsorted_timesteps_is_a_sequence(pvd):
    seq = flowseq.open_sequence(pvd, grid=GRID)
    np.testing.assert_array_equal(seq.times, [0.0, 0.1, 0.2])
    f = seq.at(0.15)
    np.testing.assert_allclose(f["U_fluid"].values.reshape(-1, 3), linear_u(GRID.center_points(), 0.15), atol=1e-12)
    assert flowseq.read_field(pvd, grid=GRID, time=0.1).attrs["time"] == 0.1
    np.testing.assert_array_equal(flowseq.open_sequence(pvd, grid=GRID, times=(0.05, 1)).times, [0.1, 0.2])


def test_series_json(points, tmp_path):
    for k, t in enumerate(TIMES):
        _vtu(tmp_path / f"s_{k}.vtu", points, t)
    spec = {"file-series-version": "1.0", "files": [{"name": f"s_{k}.vtu", "time": t} for k, t in enumerate(TIMES)]}
    (tmp_path / "s.vtu.series").write_text(json.dumps(spec))
    seq = flowseq.open_sequence(tmp_path / "s.vtu.series", grid=GRID, mapping="nearest")
    np.testing.assert_array_equal(seq.times, [0.0, 0.1, 0.2])
    (tmp_path / "bad.series").write_text('{"files": [{"name": "x.vtu"}]}')
    with pytest.raises(FlowseqError, match=r"bad\.series: cannot read the \.series file"):
        flowseq.open_sequence(tmp_path / "bad.series", grid=GRID)


def test_a_frame_on_another_mesh_is_refused(points, tmp_path):
    _vtu(tmp_path / "a.vtu", points, 0.0)
    _vtu(tmp_path / "b.vtu", points[:-5], 1.0)
    (tmp_path / "r.pvd").write_text(
        '<VTKFile type="Collection"><Collection><DataSet timestep="0" file="a.vtu"/>'
        '<DataSet timestep="1" file="b.vtu"/></Collection></VTKFile>'
    )
    seq = flowseq.open_sequence(tmp_path / "r.pvd", grid=GRID, prefetch=False)
    seq.frame(0)
    with pytest.raises(FlowseqError, match=r"frame 1 \(t=1\) is on another mesh than frame 0"):
        seq.frame(1)


def test_xml_structured_formats_with_vtk(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import numpy_to_vtk

    x = np.linspace(0, 1, 8)
    rg = vtk.vtkRectilinearGrid()
    rg.SetDimensions(8, 8, 8)
    rg.SetXCoordinates(numpy_to_vtk(x.copy()))
    rg.SetYCoordinates(numpy_to_vtk(x.copy()))
    rg.SetZCoordinates(numpy_to_vtk(x.copy()))
    zz, yy, xx = np.meshgrid(x, x, x, indexing="ij")
    nodes = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
    arr = numpy_to_vtk(np.ascontiguousarray(linear_u(nodes)))
    arr.SetName("U")
    rg.GetPointData().AddArray(arr)
    w = vtk.vtkXMLRectilinearGridWriter()
    w.SetFileName(str(tmp_path / "r.vtr"))
    w.SetInputData(rg)
    w.Write()
    sg = vtk.vtkStructuredGrid()
    sg.SetDimensions(8, 8, 8)
    p = vtk.vtkPoints()
    p.SetData(numpy_to_vtk(nodes))
    sg.SetPoints(p)
    sg.GetPointData().AddArray(arr)
    w = vtk.vtkXMLStructuredGridWriter()
    w.SetFileName(str(tmp_path / "s.vts"))
    w.SetInputData(sg)
    w.Write()
    pd_ = vtk.vtkPolyData()
    pd_.SetPoints(p)
    pd_.GetPointData().AddArray(arr)
    w = vtk.vtkXMLPolyDataWriter()
    w.SetFileName(str(tmp_path / "p.vtp"))
    w.SetInputData(pd_)
    w.Write()
    for name in ("r.vtr", "s.vts", "p.vtp"):
        ds = flowseq.read_field(tmp_path / name, grid=GRID)
        np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), linear_u(GRID.center_points()), atol=1e-12)
