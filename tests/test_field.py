"""The field data model: make_field and the column grouping rule."""

from __future__ import annotations

import numpy as np
import pytest

from flowseq import Grid, make_field
from flowseq.errors import FieldError
from flowseq.field import group_columns


def test_group_columns_rule():
    groups = group_columns(["U_x", "U_y", "U_z", "rho_fluid", "T", "V_x", "V_y", "V_z", "a_x"])
    assert groups == [
        ("U_fluid", [0, 1, 2]),
        ("rho_fluid", [3]),
        ("T", [4]),
        ("V", [5, 6, 7]),
        ("a_x", [8]),
    ]


def test_group_columns_duplicate_is_error():
    with pytest.raises(FieldError, match="'T' appears twice"):
        group_columns(["T", "T"])


def test_make_field_layout(rng):
    g = Grid([0, 0, 0], [2, 3, 4], (2, 3, 4))
    u = rng.random((2, 3, 4, 3))
    rho = rng.random((2, 3, 4))
    ds = make_field(g, {"U_fluid": u, "rho_fluid": rho}, units={"U_fluid": "m/s"})
    assert ds["U_fluid"].dims == ("x", "y", "z", "component")
    assert list(ds["component"].values) == ["x", "y", "z"]
    assert ds["rho_fluid"].dims == ("x", "y", "z")
    assert ds["U_fluid"].attrs["units"] == "m/s"
    np.testing.assert_array_equal(ds["x"], [0.5, 1.5])
    assert Grid.from_dataset(ds) == g
    # one cell's three components are contiguous
    assert ds["U_fluid"].values.strides[-1] == 8


def test_make_field_with_time(rng):
    g = Grid([0, 0, 0], [1, 1, 1], (2, 2, 2))
    ds = make_field(g, {"U_fluid": rng.random((3, 2, 2, 2, 3))}, time=[0.0, 0.5, 1.0])
    assert ds["U_fluid"].dims == ("time", "x", "y", "z", "component")
    np.testing.assert_array_equal(ds["time"], [0.0, 0.5, 1.0])


def test_make_field_shape_errors():
    g = Grid([0, 0, 0], [1, 1, 1], (2, 2, 2))
    with pytest.raises(FieldError, match=r"spatial shape \(2, 2, 3\), the grid has \(2, 2, 2\)"):
        make_field(g, {"U_fluid": np.zeros((2, 2, 3, 3))})
    with pytest.raises(FieldError, match="expected"):
        make_field(g, {"U_fluid": np.zeros((2, 2, 2, 2))})
