"""Placeholder: being written."""

from __future__ import annotations


def read_hdf5(*a, **k):
    raise NotImplementedError("read_hdf5")


def write_hdf5(*a, **k):
    raise NotImplementedError("write_hdf5")

