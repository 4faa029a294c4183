"""Placeholder: being written."""

from __future__ import annotations


def read_netcdf(*a, **k):
    raise NotImplementedError("read_netcdf")


def write_netcdf(*a, **k):
    raise NotImplementedError("write_netcdf")

