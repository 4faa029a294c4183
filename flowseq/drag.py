"""Placeholder: being written."""

from __future__ import annotations


class DragLaw:
    def __init__(self, *a, **k):
        raise NotImplementedError("DragLaw")


class SchillerNaumann:
    def __init__(self, *a, **k):
        raise NotImplementedError("SchillerNaumann")


class ConstantCd:
    def __init__(self, *a, **k):
        raise NotImplementedError("ConstantCd")


class Stokes:
    def __init__(self, *a, **k):
        raise NotImplementedError("Stokes")


class Dallavalle:
    def __init__(self, *a, **k):
        raise NotImplementedError("Dallavalle")


class HaiderLevenspiel:
    def __init__(self, *a, **k):
        raise NotImplementedError("HaiderLevenspiel")

