"""Placeholder: being written."""

from __future__ import annotations


class MRF:
    def __init__(self, *a, **k):
        raise NotImplementedError("MRF")

