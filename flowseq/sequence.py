"""Placeholder: being written."""

from __future__ import annotations


class FlowSequence:
    def __init__(self, *a, **k):
        raise NotImplementedError("FlowSequence")


def open_sequence(*a, **k):
    raise NotImplementedError("open_sequence")

