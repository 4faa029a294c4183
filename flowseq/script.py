"""Placeholder: being written."""

from __future__ import annotations


def from_script(*a, **k):
    raise NotImplementedError("from_script")

