"""Placeholder: being written."""

from __future__ import annotations


class DragForce:
    def __init__(self, *a, **k):
        raise NotImplementedError("DragForce")

