"""flowseq: one-way CFD -> DEM coupling.

Read a steady or transient CFD field onto a structured grid, stream it
lazily through xarray, blend it in time, sample it at particle positions and
turn it into drag forces (the DEM commands ``fix dragforce/field`` and
``fix dragforce/field/transient``, as a library).
"""

from __future__ import annotations

from .drag import ConstantCd, Dallavalle, DragLaw, HaiderLevenspiel, SchillerNaumann, Stokes
from .errors import FlowseqError, FlowseqWarning
from .field import make_field
from .force import DragForce
from .forces import FluidForces, OesterleDinh, RubinowKeller, SaffmanMei
from .gradient import sample_gradient
from .grid import Grid
from .io import read_field, write_coords, write_field
from .mrf import MRF
from .regions import Block, Cone, Cylinder, Sphere
from .sampling import sample
from .script import from_script, parse_script
from .sequence import FlowSequence, open_sequence
from .tracking import open_trajectories, seed_particles, track

__version__ = "0.1.0"

__all__ = [
    "Block",
    "Cylinder",
    "Cone",
    "Sphere",
    "Grid",
    "make_field",
    "read_field",
    "write_field",
    "write_coords",
    "open_sequence",
    "FlowSequence",
    "sample",
    "sample_gradient",
    "DragLaw",
    "SchillerNaumann",
    "ConstantCd",
    "Stokes",
    "Dallavalle",
    "HaiderLevenspiel",
    "DragForce",
    "FluidForces",
    "SaffmanMei",
    "RubinowKeller",
    "OesterleDinh",
    "MRF",
    "from_script",
    "parse_script",
    "track",
    "seed_particles",
    "open_trajectories",
    "FlowseqError",
    "FlowseqWarning",
]
