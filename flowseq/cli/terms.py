"""The command-line options of the forces beyond drag (:class:`flowseq.FluidForces`), for ``drag`` (and ``track``)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..force import DragForce
    from ..forces import FluidForces

__all__ = ["add_term_options", "term_kwargs", "fluid_forces"]

_LIFT = {"saffman_mei": "SaffmanMei"}
_MAGNUS = {"rubinow_keller": "RubinowKeller", "oesterle_dinh": "OesterleDinh"}


def add_term_options(p: argparse.ArgumentParser) -> None:
    """``--lift``, ``--magnus``, ``--pressure-gradient``, ``--kinematic-pressure``, ``--added-mass``, ``--torque``."""
    g = p.add_argument_group("forces beyond drag (see the README's 'Forces beyond drag')")
    g.add_argument("--lift", choices=tuple(_LIFT), help="shear lift: Saffman's with Mei's correction")
    g.add_argument("--magnus", choices=tuple(_MAGNUS), help="rotation (Magnus) lift")
    g.add_argument(
        "--pressure-gradient",
        nargs="?",
        const="velocity",
        choices=("velocity", "field"),
        help="undisturbed-flow force: rho V Du/Dt (velocity, the default) or -V grad p from the field's p (field)",
    )
    g.add_argument("--kinematic-pressure", action="store_true", help="the field's p is p/rho (OpenFOAM incompressible)")
    g.add_argument("--added-mass", type=float, default=0.0, metavar="C", help="added-mass coefficient (0.5: sphere)")
    g.add_argument("--torque", action="store_true", help="also the fluid torque on each particle")


def term_kwargs(args: argparse.Namespace) -> dict:
    """The :class:`~flowseq.FluidForces` keywords of the parsed options (empty: drag only)."""
    from .. import forces

    kw: dict = {}
    if args.lift:
        kw["lift"] = getattr(forces, _LIFT[args.lift])()
    if args.magnus:
        kw["magnus"] = getattr(forces, _MAGNUS[args.magnus])()
    if args.pressure_gradient:
        kw["pressure_gradient"] = args.pressure_gradient
        kw["kinematic_pressure"] = args.kinematic_pressure
    if args.added_mass:
        kw["added_mass"] = args.added_mass
    if args.torque:
        kw["torque"] = True
    return kw


def fluid_forces(drag: DragForce, args: argparse.Namespace) -> FluidForces | None:
    """The ``FluidForces`` of the term options over ``drag``'s field and law, or None when none is given."""
    from ..forces import FluidForces

    kw = term_kwargs(args)
    return FluidForces.from_drag(drag, **kw) if kw else None
