"""The records a parsed DEM input script gives: :class:`RegionConfig`, :class:`FixConfig`, :class:`ScriptConfig`.

Frozen dataclasses holding every keyword's value, the resolved region
objects and absolute file paths; no field file is read to make them.  The
defaults of :class:`FixConfig` are those of the keyword table
(:data:`flowseq.script.keywords.KEYWORDS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..regions import Region
from .keywords import KEYWORDS, TRANSIENT
from .lines import Source

__all__ = ["FixConfig", "RegionConfig", "ScriptConfig"]

#: FixConfig attribute -> the default of the keyword that fills it
_DEFAULTS = {kw.attr: kw.default for kw in KEYWORDS}


@dataclass(frozen=True)
class RegionConfig:
    """A ``region`` line: its ID and style, the region, or why it cannot be used.

    ``region`` is ``None`` when the line is valid DEM input that flowseq
    cannot represent (another style, ``INF``/``EDGE`` bounds, variables);
    ``unusable`` then says why, and using the region in a fix is an error.
    """

    region_id: str
    style: str
    region: Region | None
    source: Source
    unusable: str | None = None


@dataclass(frozen=True)
class FixConfig:
    """Every setting of one ``fix ... dragforce/field[/transient]`` line.

    Defaults are those of the DEM reference page; paths are absolute.

    Attributes
    ----------
    fix_id, group : str
        The fix ID and group-ID (the group is recorded, not used).
    style : str
        ``"dragforce/field"`` (also for ``dragforce``) or ``"dragforce/field/transient"``.
    source : Source
        Script name, line and text, for error messages.
    drag_law : str
        ``Schiller_Naumann``, ``const_Cd`` (or the extensions ``Stokes``,
        ``Dallavalle``, ``Haider_Levenspiel``); ``cd`` is ``Cd`` for const_Cd.
    fluid_viscosity, fluid_density : float
        [length^2/time], [mass/length^3]; density 0 when left out with
        ``use_density_field yes``.
    region_id, region : str, Region
        ``region``; the grid is ``Grid.from_region(region, binsize)``.
    binsize : float or 3 floats
        ``binsize`` [length].
    check_mesh, regular_mesh, use_density_field, interpolate, interpolate_run : bool
        The yes/no keywords (``interpolate_run`` is ``interpolateRun``).
    attenuate : float
        ``attenuate``.
    file, file_coords, file_rho, sequence_file : Path or None
        The file keywords; ``file`` is ``None`` for a steady fix only when
        ``file_coords`` is given (the builder writes it, then stops).
    mrf_region_id, mrf_region, mrf_angular_velocity : str, Region, float or None
        ``MRF_region``, ``MRF_angular_velocity`` [rad/time].
    periodic : bool
        ``is_periodic_in_time``.
    sphericity, mrf_velocity, time_interpolation, period, extrapolation :
        flowseq extensions (``sphericity``, ``MRF_velocity``,
        ``time_interpolation``, ``period``, ``extrapolation``).
    keywords : tuple of str
        The keywords written on the line, in order.
    """

    fix_id: str
    group: str
    style: str
    source: Source
    drag_law: str
    fluid_viscosity: float
    fluid_density: float
    region_id: str
    region: Region
    binsize: float | tuple[float, float, float]
    cd: float | None = _DEFAULTS["cd"]
    check_mesh: bool = _DEFAULTS["check_mesh"]
    regular_mesh: bool = _DEFAULTS["regular_mesh"]
    file: Path | None = _DEFAULTS["file"]
    file_coords: Path | None = _DEFAULTS["file_coords"]
    use_density_field: bool = _DEFAULTS["use_density_field"]
    file_rho: Path | None = _DEFAULTS["file_rho"]
    interpolate: bool = _DEFAULTS["interpolate"]
    interpolate_run: bool = _DEFAULTS["interpolate_run"]
    attenuate: float = _DEFAULTS["attenuate"]
    mrf_region_id: str | None = None
    mrf_region: Region | None = _DEFAULTS["mrf_region"]
    mrf_angular_velocity: float | None = _DEFAULTS["mrf_angular_velocity"]
    sequence_file: Path | None = _DEFAULTS["sequence_file"]
    periodic: bool = _DEFAULTS["periodic"]
    # flowseq extensions
    sphericity: float = _DEFAULTS["sphericity"]
    mrf_velocity: str = _DEFAULTS["mrf_velocity"]
    time_interpolation: str = _DEFAULTS["time_interpolation"]
    period: float | None = _DEFAULTS["period"]
    extrapolation: str = _DEFAULTS["extrapolation"]
    keywords: tuple[str, ...] = field(default=())

    @property
    def transient(self) -> bool:
        """Whether the fix is ``dragforce/field/transient``."""
        return self.style == TRANSIENT

    @property
    def has_mrf(self) -> bool:
        """Whether the fix has a rotating (MRF) region."""
        return self.mrf_region is not None


@dataclass(frozen=True)
class ScriptConfig:
    """All that was read from a script: regions by ID and fixes by ID (script order)."""

    name: str
    base_dir: Path
    regions: dict
    fixes: dict
