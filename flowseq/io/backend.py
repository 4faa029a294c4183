"""Placeholder: being written."""

from __future__ import annotations


class FlowseqBackendEntrypoint:
    def __init__(self, *a, **k):
        raise NotImplementedError("FlowseqBackendEntrypoint")

