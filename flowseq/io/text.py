"""Placeholder: being written."""

from __future__ import annotations


def read_text(*a, **k):
    raise NotImplementedError("read_text")


def write_text(*a, **k):
    raise NotImplementedError("write_text")


def write_coords(*a, **k):
    raise NotImplementedError("write_coords")

