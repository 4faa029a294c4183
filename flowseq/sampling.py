"""Placeholder: being written."""

from __future__ import annotations


def sample(*a, **k):
    raise NotImplementedError("sample")

