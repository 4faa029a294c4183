"""Placeholder: being written."""

from __future__ import annotations


def track(*a, **k):
    raise NotImplementedError("track")

