r"""Forces beyond drag from the same field: :class:`FluidForces` and its term models.

For light or large particles in a transient or sheared flow, drag is not
the whole story: the fluid's acceleration, shear and vorticity push them
too.  :class:`FluidForces` adds to the drag of :class:`~flowseq.DragForce`
(same law, same options) the undisturbed-flow (pressure-gradient) force,
added mass, Saffman–Mei shear lift, Magnus lift (:class:`RubinowKeller`,
:class:`OesterleDinh`) and the fluid torque, all in one fused numba pass
(:mod:`flowseq.kernels.forces`) that samples the velocity, its gradient
(:func:`flowseq.sample_gradient`'s rule) and, for a sequence, its time
derivative from the time blend's own weights
(:func:`flowseq.source.frames_with_rates`).

Notation: ``d = 2r`` the diameter, ``V = pi d^3/6``, ``rho`` the fluid
density, ``nu`` its kinematic viscosity (``mu = rho nu``), ``U = u - v``
the relative velocity, ``w = curl u`` the fluid vorticity, ``w_p`` the
particle's angular velocity, ``W = w/2 - w_p`` the relative rotation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

from .drag import DragLaw
from .errors import FieldError, FlowseqError, as_number
from .field import DENSITY, VELOCITY
from .force import DragForce, _check_status
from .kernels import args as _args
from .kernels import forces as _kf
from .kernels import terms as _kt
from .kernels._jit import run
from .particles import as_vectors, particle_arrays
from .source import Frames, frames_with_rates, pack_frames
from .status import DRAG_COUNTS, tally
from .time_interp import as_time

if TYPE_CHECKING:
    import xarray as xr

    from .regions import Region
    from .source import FieldSource

__all__ = ["FluidForces", "LiftModel", "MagnusModel", "SaffmanMei", "RubinowKeller", "OesterleDinh", "TERMS"]

#: the names of the terms, in the order of the output slots
TERMS = ("lift", "magnus", "pressure_gradient", "added_mass")
#: the pressure-gradient choices (``True`` is ``"velocity"``)
PressureGradient = Literal["velocity", "field"]

_SLOTS = {
    "drag": _kf.OUT_DRAG,
    "lift": _kf.OUT_LIFT,
    "magnus": _kf.OUT_MAGNUS,
    "pressure_gradient": _kf.OUT_PRESSURE,
    "added_mass": _kf.OUT_ADDED_MASS,
    "total": _kf.OUT_TOTAL,
    "torque": _kf.OUT_TORQUE,
}
_NO_VECTORS = np.zeros((1, 3))
_NO_COUPLING = np.zeros((1, _kf.N_COUPLING))


class _Model:
    """A parameter-free force model: compared and printed by its class."""

    kernel_code = 0
    name = ""

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other)

    def __hash__(self) -> int:
        return hash(type(self))

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class LiftModel(_Model):
    """Base of the shear-lift models (``lift=``)."""


class MagnusModel(_Model):
    """Base of the rotation-lift models (``magnus=``)."""


class SaffmanMei(LiftModel):
    r"""Saffman's shear lift with Mei's correction for finite Reynolds numbers.

    Notes
    -----
    .. math::

        F = 1.615\, d^2 (\mu \rho)^{1/2} |\omega|^{-1/2}\, C(Re_p, Re_s)\, (U \times \omega),

        Re_p = |U| d/\nu, \quad Re_s = |\omega| d^2/\nu, \quad \beta = Re_s/(2 Re_p),

        C = (1 - 0.3314\,\beta^{1/2})\, e^{-Re_p/10} + 0.3314\,\beta^{1/2} \quad (Re_p \le 40),
        \qquad C = 0.0524\,(\beta Re_p)^{1/2} \quad (Re_p > 40).

    Above ``Re_p = 40`` (and for ``nu = 0``) this is ``1.615 * 0.0524 /
    sqrt(2) rho d^3 (U x w)``, independent of the viscosity.  Saffman's
    analysis needs ``Re_p << Re_s^{1/2}``; Mei's fit covers ``0.1 <= Re_p
    <= 100`` and ``0.005 <= beta <= 0.4``.  A particle lagging the fluid
    (``U`` along the flow) is pushed towards the faster fluid.  Zero ``U``
    or ``w`` gives exactly 0.

    References
    ----------
    P. G. Saffman, "The lift on a small sphere in a slow shear flow",
    J. Fluid Mech. 22 (1965) 385-400; corrigendum 31 (1968) 624.
    R. Mei, "An approximate expression for the shear lift force on a
    spherical particle at finite Reynolds number", Int. J. Multiphase Flow
    18 (1992) 145-147.
    """

    kernel_code = _kt.LIFT_SAFFMAN_MEI
    name = "saffman_mei"


class RubinowKeller(MagnusModel):
    r"""Magnus lift of a spinning sphere at small Reynolds number (Rubinow and Keller).

    Notes
    -----
    .. math:: F = \frac{\pi}{8} \rho\, d^3\, \Omega_{rel} \times U, \qquad \Omega_{rel} = \tfrac12 \omega - \omega_p .

    Valid for ``Re_p << 1``; zero ``W`` or ``U`` gives exactly 0.

    References
    ----------
    S. I. Rubinow and J. B. Keller, "The transverse force on a spinning
    sphere moving in a viscous fluid", J. Fluid Mech. 11 (1961) 447-459.
    """

    kernel_code = _kt.MAGNUS_RUBINOW_KELLER
    name = "rubinow_keller"


class OesterleDinh(MagnusModel):
    r"""Magnus lift with Oesterlé and Bui Dinh's coefficient for higher rotational Reynolds numbers.

    Notes
    -----
    .. math::

        F = \frac{\pi}{8} \rho\, d^2\, C_L\, |U| \frac{\Omega_{rel} \times U}{|\Omega_{rel}|},

        C_L = 0.45 + \left(\frac{Re_r}{Re_p} - 0.45\right) \exp(-0.05684\, Re_r^{0.4} Re_p^{0.3}),
        \quad Re_r = |\Omega_{rel}| d^2/\nu .

    Fitted for ``Re_p < 140``; as ``Re -> 0`` ``C_L -> Re_r/Re_p`` and the
    force tends to :class:`RubinowKeller`'s.  ``C_L = 0.45`` for ``nu = 0``.

    References
    ----------
    B. Oesterlé and T. Bui Dinh, "Experiments on the lift of a spinning
    sphere in a range of intermediate Reynolds numbers", Exp. Fluids 25
    (1998) 16-22.
    """

    kernel_code = _kt.MAGNUS_OESTERLE_DINH
    name = "oesterle_dinh"


def _model(what: str, value, base: type, choices: tuple[type, ...]):
    if value is None or isinstance(value, base):
        return value
    listed = ", ".join(f"flowseq.{c.__name__}()" for c in choices)
    raise FlowseqError(f"{what} must be None or one of {listed}, got {value!r}")


class FluidForces:
    r"""Drag plus the fluid forces beyond it, and the fluid torque, on spherical particles.

    Parameters
    ----------
    field : xr.Dataset or FlowSequence
        As for :class:`~flowseq.DragForce`.
    drag_model : DragLaw
        The drag law; its ``fluid_viscosity`` and ``fluid_density`` serve every term.
    region : Block, Cylinder, Cone or Sphere
        Only particles inside it feel any term; all others get exactly zero.
    lift : SaffmanMei, optional
        Shear lift.
    magnus : RubinowKeller or OesterleDinh, optional
        Rotation (Magnus) lift.
    pressure_gradient : bool or {"velocity", "field"}
        ``True``/``"velocity"``: the undisturbed-flow force ``rho V Du/Dt``;
        ``"field"``: ``-V grad p`` from the field's pressure variable.
    added_mass : float
        ``C_A`` (0.5 for a sphere; 0 switches it off).
    torque : bool
        Also compute the fluid torque.
    kinematic_pressure : bool
        With ``pressure_gradient="field"``: ``p`` is ``p/rho`` (OpenFOAM's
        incompressible solvers), so the force is multiplied by ``rho``.
    pressure : str
        The pressure variable (default ``"p"``).
    **drag_options
        ``attenuate``, ``interpolate_run``, ``check_mesh``,
        ``use_density_field``, ``mrf``, ``outside`` of
        :class:`~flowseq.DragForce`.  ``attenuate`` scales the drag only;
        the density (constant or field) serves every term; with ``mrf``
        every term sees the field as the lab does (the frozen rotor read at
        the rotated position, its velocity, gradient, ``du/dt`` and pressure
        gradient turned: :func:`flowseq.kernels.mrf.lab_kinematics`).

    Notes
    -----
    With ``V = pi d^3/6``, ``U = u - v``, ``w = curl u`` and ``W = w/2 - w_p``:

    - drag: that of :class:`~flowseq.DragForce`;
    - pressure gradient: ``F = rho V Du/Dt`` (the force the fluid would
      exert on the fluid the particle displaces), ``Du/Dt = du/dt + (grad
      u) u``; or ``F = -V grad p`` (times ``rho`` for a kinematic pressure);
    - added mass: ``F = C_A rho V (Du/Dt - dv/dt)``, ``dv/dt`` the
      particles' ``accelerations`` (0 when not given: the part an
      integrator that treats ``-C_A rho V dv/dt`` implicitly adds, see
      :meth:`coupling`);
    - lift: :class:`SaffmanMei`; Magnus: :class:`RubinowKeller`, :class:`OesterleDinh`;
    - torque: ``T = (rho/2)(d/2)^5 C_R |W| W`` with ``C_R = 64 pi/Re_r``
      for ``Re_r = |W| d^2/nu <= 32`` (Stokes: ``T = pi mu d^3 W``) and
      ``C_R = 12.9 Re_r^{-1/2} + 128.4/Re_r`` above (Dennis et al.), 0 for ``nu = 0``.

    The velocity gradient is the exact gradient of the trilinear
    interpolant (:func:`flowseq.sample_gradient`: exact for a linear field,
    also in the boundary half cells), whatever ``interpolate_run`` says for
    the drag's velocity; ``du/dt`` uses the time-derivative weights of the
    sequence's own blend (linear or cubic, across the periodic wrap) and is
    0 for a steady field.  ``Du/Dt`` uses the trilinear velocity.

    References
    ----------
    M. R. Maxey and J. J. Riley, "Equation of motion for a small rigid
    sphere in a nonuniform flow", Phys. Fluids 26 (1983) 883-889 (pressure
    gradient and added mass).  S. C. R. Dennis, S. N. Singh and D. B.
    Ingham, "The steady flow due to a rotating sphere at low and moderate
    Reynolds numbers", J. Fluid Mech. 101 (1980) 257-279 (torque).
    C. Crowe, J. Schwarzkopf, M. Sommerfeld and Y. Tsuji, Multiphase Flows
    with Droplets and Particles, 2nd ed., CRC Press, 2012, ch. 4 (all terms).

    Examples
    --------
    >>> import numpy as np, flowseq
    >>> grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (8, 8, 8))
    >>> x, y, z = np.meshgrid(*grid.centers(), indexing="ij")
    >>> u = np.stack([2.0 * y, 0 * y, 0 * y], axis=-1)           # simple shear, rate 2
    >>> ff = flowseq.FluidForces(flowseq.make_field(grid, {"U_fluid": u}), flowseq.Stokes(1e-3, 1000.0),
    ...                          region=flowseq.Block(0, 1, 0, 1, 0, 1), lift=flowseq.SaffmanMei())
    >>> f = ff.compute([[0.5, 0.5, 0.5]], [[0.0, 0.0, 0.0]], [1e-3])
    >>> sorted(f), bool(f["lift"][0, 1] > 0)                     # lifted towards the faster fluid
    (['drag', 'lift', 'total'], True)
    """

    def __init__(
        self,
        field: xr.Dataset | FieldSource,
        drag_model: DragLaw,
        *,
        region: Region,
        lift: LiftModel | None = None,
        magnus: MagnusModel | None = None,
        pressure_gradient: bool | PressureGradient = False,
        added_mass: float = 0.0,
        torque: bool = False,
        kinematic_pressure: bool = False,
        pressure: str = "p",
        **drag_options,
    ) -> None:
        self._args = (field, drag_model)
        self._options = dict(
            region=region,
            lift=lift,
            magnus=magnus,
            pressure_gradient=pressure_gradient,
            added_mass=added_mass,
            torque=torque,
            kinematic_pressure=kinematic_pressure,
            pressure=pressure,
            **drag_options,
        )
        self.drag = DragForce(field, drag_model, region=region, **drag_options)
        self.source = self.drag.source
        self.lift = _model("lift", lift, LiftModel, (SaffmanMei,))
        self.magnus = _model("magnus", magnus, MagnusModel, (RubinowKeller, OesterleDinh))
        self.pressure_gradient = _pressure_mode(pressure_gradient)
        self.added_mass = as_number("added_mass", added_mass, nonnegative=True)
        self.torque = bool(torque)
        self.kinematic_pressure = bool(kinematic_pressure)
        self.pressure = str(pressure)
        self.terms = tuple(
            name
            for name, on in zip(
                TERMS, (self.lift, self.magnus, self.pressure_gradient, self.added_mass != 0.0), strict=True
            )
            if on
        )
        self._names = [VELOCITY]
        if self.drag.use_density_field:
            self._names.append(DENSITY)
        if self.pressure_gradient == "field":
            if self.pressure not in set(self.source.variables):
                raise FieldError(
                    f"pressure_gradient='field' needs a pressure variable {self.pressure!r} in the field; it has "
                    f"{', '.join(sorted(self.source.variables))}; pass pressure=<name>, or pressure_gradient=True "
                    "for rho V Du/Dt from the velocity"
                )
            self._names.append(self.pressure)
        t = np.zeros(_kf.N_TERMS)
        t[4] = 0 if self.lift is None else self.lift.kernel_code
        t[5] = 0 if self.magnus is None else self.magnus.kernel_code
        t[6] = {None: 0, "velocity": 1, "field": 2}[self.pressure_gradient]
        t[7] = self.added_mass
        t[8] = 1.0 if self.torque else 0.0
        t[9] = 1.0 if self.kinematic_pressure else 0.0
        t[10] = 1.0 if self.source.is_transient else 0.0
        self._terms = t
        self._frames: Frames | None = None
        if not self.source.is_transient:
            self._frames = self._pack(frames_with_rates(self.source, None, self._names))

    @classmethod
    def from_drag(cls, drag: DragForce, **terms) -> FluidForces:
        """The ``FluidForces`` over the field, law and options of ``drag``, with the given ``terms`` keywords."""
        if not isinstance(drag, DragForce):
            raise FlowseqError(f"from_drag needs a flowseq.DragForce, got {type(drag).__name__}")
        field, model = drag._args
        return cls(field, model, **drag._options, **terms)

    def __reduce__(self):
        """Pickled as its constructor arguments, like :class:`~flowseq.DragForce`."""
        return (_rebuild, (self._args, self._options))

    @property
    def drag_only(self) -> bool:
        """Whether no term beyond the drag (and no torque) is on: :meth:`compute` is then ``DragForce.compute``."""
        return not self.terms and not self.torque

    @property
    def is_transient(self) -> bool:
        """Whether the field depends on time (``time`` is then required)."""
        return self.drag.is_transient

    @property
    def grid(self):
        return self.drag.grid

    @property
    def region(self) -> Region:
        return self.drag.region

    @property
    def model(self) -> DragLaw:
        return self.drag.model

    def __repr__(self) -> str:
        on = [f"lift={self.lift!r}"] if self.lift else []
        on += [f"magnus={self.magnus!r}"] if self.magnus else []
        on += [f"pressure_gradient={self.pressure_gradient!r}"] if self.pressure_gradient else []
        on += [f"added_mass={self.added_mass!r}"] if self.added_mass else []
        on += ["torque=True"] if self.torque else []
        return f"FluidForces({self.drag!r}, {', '.join(on) or 'drag only'})"

    # -- per call ----------------------------------------------------------
    def _pack(self, terms) -> Frames:
        fr = pack_frames(terms, self.grid, self._names)
        none = np.zeros(1, dtype=fr.dtype)
        for name in (DENSITY, "_pressure"):
            fr.arrays.setdefault(name, (none,) * 4)
        if self.pressure_gradient == "field":
            fr.arrays["_pressure"] = fr.arrays[self.pressure]
        return fr

    def _frames_for(self, time, n: int) -> Frames:
        if self._frames is not None:
            return self._frames
        if time is None:
            raise FlowseqError("a FlowSequence needs a time: pass time=... to compute()")
        return self._pack(frames_with_rates(self.source, time, self._names, npoints=n))

    def _run(self, positions, velocities, radii, time, angular_velocities, accelerations, coupling: bool):
        """One fused pass: the ``(N_OUT, N, 3)`` outputs, the coupling columns (or None) and the status."""
        pos, vel, rad = particle_arrays(positions, velocities, radii)
        n = pos.shape[0]
        omp = _NO_VECTORS if angular_velocities is None else as_vectors("angular_velocities", angular_velocities, n)
        acc = _NO_VECTORS if accelerations is None else as_vectors("accelerations", accelerations, n)
        t = as_time(time)
        fr = self._frames_for(t, n)
        out = np.empty((_kf.N_OUT, n, 3))
        cpl = np.empty((n, _kf.N_COUPLING)) if coupling else _NO_COUPLING
        status = _check_status(None, n)
        if n:
            params = _args.set_weights(self.drag._drag_params, fr.weights, fr.n)
            terms = self._terms.copy()
            terms[0:4] = fr.rates
            terms[11] = 1.0 if coupling else 0.0
            terms[12] = 0.0 if angular_velocities is None else 1.0
            terms[13] = 0.0 if accelerations is None else 1.0
            frames = (fr.arrays[VELOCITY], fr.arrays[DENSITY], fr.arrays["_pressure"])
            mrf = self.drag._mrf_rows(t)
            counts = run(_kf.forces, n, (pos, vel, rad, omp, acc), frames, params, terms, mrf, (out, cpl, status))
            if any(counts):
                self.drag.raise_for_status(tally(DRAG_COUNTS, counts), status, pos, vel, rad, t)
        return out, (cpl if coupling else None), status

    def compute(
        self,
        positions: ArrayLike,
        velocities: ArrayLike,
        radii: ArrayLike,
        time: float | None = None,
        angular_velocities: ArrayLike | None = None,
        accelerations: ArrayLike | None = None,
    ) -> dict[str, np.ndarray]:
        """Every enabled force (and the torque) on each particle.

        Parameters
        ----------
        positions, velocities : (N, 3) array_like
            [length], [length/time].
        radii : (N,) array_like
            [length], >= 0.
        time : float, optional
            [time]; required for a transient field.
        angular_velocities : (N, 3) array_like, optional
            The particles' angular velocities ``w_p`` [1/time] (Magnus, torque); default 0.
        accelerations : (N, 3) array_like, optional
            The particles' accelerations ``dv/dt`` [length/time^2] (added mass); default 0.

        Returns
        -------
        dict of str to (N, 3) float64 ndarray
            ``"drag"``, one entry per enabled term (``"lift"``, ``"magnus"``,
            ``"pressure_gradient"``, ``"added_mass"``), ``"total"`` (the sum
            of the forces) [force] and, with ``torque=True``, ``"torque"``
            [force length].  All exactly 0 outside the region.  With the drag
            alone, ``"total"`` is the ``"drag"`` array itself (one
            ``DragForce.compute`` call).

        Raises
        ------
        ParticleInputError, MeshCheckError, OutsideWindowError
            As :meth:`flowseq.DragForce.compute`.
        """
        if self.drag_only:
            f = self.drag.compute(positions, velocities, radii, time=time)
            return {"drag": f, "total": f}
        out, _, _ = self._run(positions, velocities, radii, time, angular_velocities, accelerations, False)
        names = ("drag",) + self.terms + ("total",) + (("torque",) if self.torque else ())
        return {name: out[_SLOTS[name]] for name in names}

    def coupling(
        self,
        positions: ArrayLike,
        velocities: ArrayLike,
        radii: ArrayLike,
        time: float | None = None,
        angular_velocities: ArrayLike | None = None,
    ) -> dict[str, np.ndarray]:
        r"""What an integrator needs to treat drag, added mass and torque implicitly.

        With these, a particle of mass ``m`` and moment of inertia ``I`` obeys

        .. math::

            (m + m_A)\, \dot v = k\,(u - v) + F_{ex} + F_{body}, \qquad
            I\, \dot\omega_p = k_r\, (\Omega_f - \omega_p),

        where ``k (u - v)`` is the drag (``k`` evaluated at the current state:
        freeze it over a step, or re-linearise), ``F_ex`` every other force
        with ``C_A rho V Du/Dt`` in it (the part of the added mass that does
        not depend on the particle's acceleration) and ``m_A = C_A rho V``
        the added mass, so that no time-step restriction comes from it.

        Returns
        -------
        dict of str to ndarray
            ``"fluid_velocity"`` ``u`` (N, 3); ``"drag_coefficient"`` ``k`` (N,)
            [mass/time]; ``"explicit_force"`` ``F_ex`` (N, 3);
            ``"added_mass"`` ``m_A`` (N,) [mass]; ``"fluid_rotation"``
            ``Omega_f = w/2`` (N, 3) [1/time]; ``"torque_coefficient"`` ``k_r``
            (N,) [mass length^2/time] (0 without ``torque=True``).  All 0
            outside the region.
        """
        _, cpl, _ = self._run(positions, velocities, radii, time, angular_velocities, None, True)
        return {
            "fluid_velocity": cpl[:, 0:3],
            "explicit_force": cpl[:, 3:6],
            "fluid_rotation": cpl[:, 6:9],
            "drag_coefficient": cpl[:, 9],
            "added_mass": cpl[:, 10],
            "torque_coefficient": cpl[:, 11],
        }


def _pressure_mode(value) -> str | None:
    if value is False or value is None:
        return None
    if value is True:
        return "velocity"
    if value in ("velocity", "field"):
        return value
    raise FlowseqError(
        f"pressure_gradient={value!r} is not a valid choice; use False, True (= 'velocity': rho V Du/Dt) "
        "or 'field' (-V grad p from the field's pressure)"
    )


def _rebuild(args: tuple, options: dict) -> FluidForces:
    return FluidForces(*args, **options)
