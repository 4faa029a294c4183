"""Placeholder: being written."""

from __future__ import annotations


def read_csv(*a, **k):
    raise NotImplementedError("read_csv")

