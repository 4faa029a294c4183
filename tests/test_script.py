"""DEM input-script reader: parsing to configs (exhaustive) and building drag forces."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import flowseq
from flowseq import Block, Cone, Cylinder, Sphere
from flowseq.errors import FieldFileError, FlowseqWarning, GridError, ScriptError
from flowseq.grid import Grid
from flowseq.script import PAGE_KEYWORDS, STEADY, TRANSIENT, FixConfig, build, from_script, parse_script

# the reference page's two example lines, verbatim
EXAMPLE_1 = "fix drag all dragforce Schiller_Naumann fluid_viscosity 0.0002 fluid_density 1000 region water"
EXAMPLE_2 = (
    "fix drag all dragforce Schiller_Naumann fluid_viscosity 0.0002 fluid_density 1000 region water "
    "MRF_region rotating_region MRF_angular_velocity 1"
)
REGIONS = "region water block 0 1 0 1 0 1 units box\nregion rotating_region cylinder z 0.5 0.5 0.25 0 1 side in\n"
BASE = "Schiller_Naumann fluid_viscosity 0.0002 fluid_density 1000 region water binsize 0.5"


def one_fix(text: str) -> FixConfig:
    fixes = parse_script(text).fixes
    assert len(fixes) == 1
    return next(iter(fixes.values()))


def steady(extra: str = "", law: str = BASE) -> FixConfig:
    return one_fix(REGIONS + f"fix d all dragforce/field {law} file u.txt {extra}\n")


def transient(extra: str = "", law: str = BASE) -> FixConfig:
    return one_fix(REGIONS + f"fix d all dragforce/field/transient {law} sequence_file seq.txt {extra}\n")


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    """Run every test in its own empty folder (relative names resolve there for text scripts)."""
    monkeypatch.chdir(tmp_path)


# ---------------------------------------------------------------------------
# the page's examples
# ---------------------------------------------------------------------------
def test_example_1_completed_configures(tmp_path):
    cfg = one_fix(REGIONS + EXAMPLE_1 + " binsize 0.25 file u.txt")
    assert cfg.fix_id == "drag" and cfg.group == "all"
    assert cfg.style == STEADY  # "dragforce" is read as dragforce/field
    assert cfg.drag_law == "Schiller_Naumann"
    assert cfg.fluid_viscosity == 0.0002 and cfg.fluid_density == 1000.0
    assert cfg.region_id == "water" and cfg.region == Block(0, 1, 0, 1, 0, 1)
    assert cfg.binsize == 0.25
    assert cfg.file == tmp_path.resolve() / "u.txt"
    # the page's defaults
    assert (cfg.check_mesh, cfg.regular_mesh, cfg.interpolate, cfg.interpolate_run) == (False, True, False, True)
    assert cfg.attenuate == 1.0 and cfg.use_density_field is False
    assert cfg.file_coords is None and cfg.file_rho is None and cfg.cd is None
    assert cfg.mrf_region is None and cfg.mrf_angular_velocity is None and not cfg.has_mrf
    assert cfg.sequence_file is None and cfg.periodic is False and not cfg.transient
    assert Grid.from_region(cfg.region, cfg.binsize).shape == (4, 4, 4)


def test_example_2_completed_configures_mrf():
    cfg = one_fix(REGIONS + EXAMPLE_2 + " binsize 0.25 file u.txt")
    assert cfg.mrf_region_id == "rotating_region"
    assert cfg.mrf_region == Cylinder("z", 0.5, 0.5, 0.25, 0, 1)
    assert cfg.mrf_angular_velocity == 1.0 and cfg.mrf_velocity == "absolute"
    assert cfg.region == Block(0, 1, 0, 1, 0, 1)


@pytest.mark.parametrize("line", [pytest.param(EXAMPLE_1, id="ex1"), pytest.param(EXAMPLE_2, id="ex2")])
@pytest.mark.parametrize("regions", [pytest.param(REGIONS, id="regions"), pytest.param("", id="bare")])
def test_examples_as_they_stand_name_all_missing_keywords(line, regions):
    with pytest.raises(
        ScriptError, match=r"<script>:\d+: fix drag \(dragforce/field\): missing obligatory keywords: binsize, file;"
    ):
        parse_script(regions + line)


def test_missing_message_lists_valid_keywords_and_quotes_line():
    with pytest.raises(ScriptError) as info:
        parse_script(REGIONS + EXAMPLE_1)
    msg = str(info.value)
    for kw in PAGE_KEYWORDS[STEADY]:
        assert kw in msg
    assert "line 3: " + EXAMPLE_1 in msg


# ---------------------------------------------------------------------------
# every keyword with a non-default value
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "extra, attr, expected",
    [
        pytest.param("check_mesh yes", "check_mesh", True, id="check_mesh"),
        pytest.param("regular_mesh no", "regular_mesh", False, id="regular_mesh"),
        pytest.param("interpolate yes", "interpolate", True, id="interpolate"),
        pytest.param("interpolateRun no", "interpolate_run", False, id="interpolateRun"),
        pytest.param("attenuate 0.5", "attenuate", 0.5, id="attenuate"),
        pytest.param("use_density_field no", "use_density_field", False, id="use_density_field-no"),
        pytest.param("check_mesh no", "check_mesh", False, id="check_mesh-no"),
        pytest.param("file_rho rho.txt", "file_rho", "rho.txt", id="file_rho"),
        pytest.param("file_coords c.txt", "file_coords", "c.txt", id="file_coords"),
        pytest.param(
            "MRF_velocity relative MRF_region rotating_region MRF_angular_velocity 2",
            "mrf_velocity",
            "relative",
            id="MRF_velocity-ext",
        ),
    ],
)
def test_steady_keyword_maps_to_field(tmp_path, extra, attr, expected):
    cfg = steady(extra)
    if isinstance(expected, str) and expected.endswith(".txt"):
        expected = tmp_path.resolve() / expected
    assert getattr(cfg, attr) == expected
    assert extra.split()[0] in cfg.keywords


@pytest.mark.parametrize(
    "extra, attr, expected",
    [
        pytest.param("is_periodic_in_time yes", "periodic", True, id="is_periodic_in_time"),
        pytest.param("interpolate yes", "interpolate", True, id="interpolate"),
        pytest.param("time_interpolation cubic", "time_interpolation", "cubic", id="time_interpolation-ext"),
        pytest.param("extrapolation hold", "extrapolation", "hold", id="extrapolation-ext"),
        pytest.param("is_periodic_in_time yes period 4.5", "period", 4.5, id="period-ext"),
        pytest.param("attenuate 2", "attenuate", 2.0, id="attenuate"),
    ],
)
def test_transient_keyword_maps_to_field(extra, attr, expected):
    cfg = transient(extra)
    assert cfg.style == TRANSIENT and cfg.transient
    assert getattr(cfg, attr) == expected


def test_transient_defaults(tmp_path):
    cfg = transient()
    assert cfg.sequence_file == tmp_path.resolve() / "seq.txt"
    assert cfg.file is None and cfg.periodic is False
    assert (cfg.time_interpolation, cfg.period, cfg.extrapolation) == ("linear", None, "error")


def test_all_keywords_at_once(tmp_path):
    cfg = one_fix(
        REGIONS + "fix f g dragforce/field const_Cd Cd 0.47 fluid_viscosity 1e-3 fluid_density 998 region water "
        "binsize 0.1 0.2 0.25 check_mesh yes regular_mesh no file u.nc file_coords c.txt "
        "use_density_field yes file_rho r.txt interpolate yes interpolateRun no attenuate 0.25 "
        "MRF_region rotating_region MRF_angular_velocity -3.5\n"
    )
    base = tmp_path.resolve()
    assert (cfg.fix_id, cfg.group, cfg.drag_law, cfg.cd) == ("f", "g", "const_Cd", 0.47)
    assert (cfg.fluid_viscosity, cfg.fluid_density) == (1e-3, 998.0)
    assert cfg.binsize == (0.1, 0.2, 0.25)
    assert Grid.from_region(cfg.region, cfg.binsize).shape == (10, 5, 4)
    assert (cfg.check_mesh, cfg.regular_mesh, cfg.interpolate, cfg.interpolate_run) == (True, False, True, False)
    assert (cfg.file, cfg.file_coords, cfg.file_rho) == (base / "u.nc", base / "c.txt", base / "r.txt")
    assert cfg.use_density_field is True and cfg.attenuate == 0.25
    assert cfg.mrf_angular_velocity == -3.5
    assert cfg.keywords[:3] == ("Cd", "fluid_viscosity", "fluid_density")


def test_keywords_in_any_order_after_the_law():
    a = steady(law="Schiller_Naumann binsize 0.5 region water fluid_density 1000 fluid_viscosity 0.0002")
    b = steady()
    assert (a.region, a.binsize, a.fluid_density, a.fluid_viscosity) == (
        b.region,
        b.binsize,
        b.fluid_density,
        b.fluid_viscosity,
    )


def test_use_density_field_makes_fluid_density_optional():
    cfg = steady(
        "use_density_field yes file_rho rho.txt", law="Schiller_Naumann fluid_viscosity 0.0002 region water binsize 0.5"
    )
    assert cfg.use_density_field and cfg.fluid_density == 0.0  # the page's default


def test_transient_use_density_field_needs_no_file_rho():
    cfg = transient("use_density_field yes", law="Schiller_Naumann fluid_viscosity 0.0002 region water binsize 0.5")
    assert cfg.use_density_field and cfg.file_rho is None


@pytest.mark.parametrize(
    "law, name, attrs",
    [
        pytest.param("Stokes", "Stokes", {}, id="Stokes"),
        pytest.param("Dallavalle", "Dallavalle", {}, id="Dallavalle"),
        pytest.param("Haider_Levenspiel", "Haider_Levenspiel", {"sphericity": 1.0}, id="HL-default"),
        pytest.param("Haider_Levenspiel sphericity 0.8", "Haider_Levenspiel", {"sphericity": 0.8}, id="HL-0.8"),
    ],
)
def test_extension_drag_laws(law, name, attrs):
    cfg = steady(law=f"{law} fluid_viscosity 0.0002 fluid_density 1000 region water binsize 0.5")
    assert cfg.drag_law == name
    for k, v in attrs.items():
        assert getattr(cfg, k) == v


@pytest.mark.parametrize(
    "token, value",
    [("1e-3", 1e-3), ("0.0002", 2e-4), ("1000", 1000.0), (".5", 0.5), ("5.", 5.0), ("-2.5E+02", -250.0), ("+3", 3.0)],
)
def test_dem_numbers(token, value):
    assert steady(f"attenuate {token}").attenuate == value


@pytest.mark.parametrize("token", ["nan", "inf", "1_000", "0x10", "1e", "abc", "1,5"])
def test_bad_numbers(token):
    with pytest.raises(ScriptError, match=rf"fix d \(dragforce/field\): attenuate must be a number .* got '{token}'"):
        steady(f"attenuate {token}")


def test_overflowing_number():
    with pytest.raises(ScriptError, match=r"attenuate must be a finite number, got '1e999'"):
        steady("attenuate 1e999")


def test_variable_gets_a_hint():
    with pytest.raises(ScriptError, match=r"got '\$\{visc\}' \(flowseq does not expand DEM variables"):
        steady(law="Schiller_Naumann fluid_viscosity ${visc} fluid_density 1000 region water binsize 0.5")


@pytest.mark.parametrize("flag", ["check_mesh", "regular_mesh", "interpolate", "interpolateRun", "use_density_field"])
def test_flags_take_yes_or_no(flag):
    with pytest.raises(ScriptError, match=rf"{flag} takes yes or no, got 'true'"):
        steady(f"{flag} true")


def test_periodic_flag_takes_yes_or_no():
    with pytest.raises(ScriptError, match=r"is_periodic_in_time takes yes or no, got 'Yes'"):
        transient("is_periodic_in_time Yes")


# ---------------------------------------------------------------------------
# fix-line errors
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, match",
    [
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u.txt interpolaterun no",
            r"<script>:3: fix d \(dragforce/field\): unknown keyword 'interpolaterun' "
            r"\(did you mean 'interpolateRun'\?\); valid keywords for dragforce/field: fluid_viscosity, "
            r"fluid_density, Cd, region, binsize, check_mesh, regular_mesh, file, file_coords",
            id="unknown-keyword",
        ),
        pytest.param(
            "fix d all dragforce/field/transient " + BASE + " sequence_file s.txt file u.txt",
            r"'file' is not allowed with dragforce/field/transient.*valid keywords for "
            r"dragforce/field/transient: .*sequence_file, is_periodic_in_time",
            id="file-in-transient",
        ),
        pytest.param(
            "fix d all dragforce/field/transient " + BASE + " sequence_file s.txt file_rho r.txt",
            r"'file_rho' is not allowed with dragforce/field/transient",
            id="file_rho-in-transient",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u.txt sequence_file s.txt",
            r"'sequence_file' is only for dragforce/field/transient; valid keywords for dragforce/field",
            id="sequence_file-in-steady",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u.txt time_interpolation cubic",
            r"'time_interpolation' is only for dragforce/field/transient",
            id="time_interp-in-steady",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u.txt binsize 0.25",
            r"keyword 'binsize' is given twice",
            id="twice",
        ),
        pytest.param("fix d all dragforce/field " + BASE + " file", r"keyword 'file' needs a value", id="no-value"),
        pytest.param(
            "fix d all dragforce/field region water " + BASE + " file u.txt",
            r"the first argument after the style must be the drag law \(Schiller_Naumann, const_Cd; "
            r"flowseq extensions: Stokes, Dallavalle, Haider_Levenspiel\), got 'region'",
            id="law-not-first",
        ),
        pytest.param(
            "fix d all dragforce/field schiller_naumann fluid_viscosity 1",
            r"got 'schiller_naumann' \(did you mean 'Schiller_Naumann'\?\)",
            id="law-case",
        ),
        pytest.param("fix d all dragforce/field", r"must be the drag law .* got nothing", id="no-law"),
        pytest.param(
            "fix d all dragforce/fields " + BASE,
            r"unknown fix style 'dragforce/fields' \(did you mean 'dragforce/field'\?\); flowseq reads "
            r"dragforce, dragforce/field, dragforce/field/transient",
            id="style-typo",
        ),
        pytest.param("fix dragforce/field", r"the ID or the group-ID is missing", id="short-fix"),
        pytest.param(
            "fix d dragforce/field " + BASE + " file u",
            r"the group-ID is missing: a fix line reads 'fix ID group-ID dragforce/field \.\.\.' "
            r"\(e\.g\. 'fix d all dragforce/field \.\.\.'\)",
            id="no-group",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u.txt Cd 0.4",
            r"keyword 'Cd' is only for the const_Cd drag law \(this fix uses Schiller_Naumann\)",
            id="Cd-SN",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u.txt sphericity 0.5",
            r"'sphericity' is only for the Haider_Levenspiel drag law",
            id="sphericity-SN",
        ),
        pytest.param(
            "fix d all dragforce/field const_Cd fluid_viscosity 1 fluid_density 1 region water binsize 0.5 file u.txt",
            r"missing obligatory keyword: Cd;",
            id="const_Cd-no-Cd",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_density 1 region water binsize 0.5 file u",
            r"missing obligatory keyword: fluid_viscosity;",
            id="no-viscosity",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1 region water binsize 0.5 file u",
            r"missing obligatory keyword: fluid_density;",
            id="no-density",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1 fluid_density 1 binsize 0.5 file u",
            r"missing obligatory keyword: region;",
            id="no-region",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1 region water binsize 0.5 "
            "use_density_field yes file u",
            r"missing obligatory keyword: file_rho \(use_density_field yes needs file_rho\)",
            id="no-file_rho",
        ),
        pytest.param(
            "fix d all dragforce/field/transient " + BASE,
            r"missing obligatory keyword: sequence_file; valid keywords for dragforce/field/transient",
            id="no-sequence_file",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann",
            r"missing obligatory keywords: fluid_viscosity, fluid_density, region, binsize, file;",
            id="all-missing",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_viscosity -1 fluid_density 1 region water "
            "binsize 0.5 file u",
            r"fluid_viscosity must be >= 0, got -1",
            id="neg-viscosity",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1 fluid_density -1 region water "
            "binsize 0.5 file u",
            r"fluid_density must be >= 0, got -1",
            id="neg-density",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1 fluid_density 1 region water "
            "binsize 0 file u",
            r"binsize must be positive, got 0",
            id="zero-binsize",
        ),
        pytest.param(
            "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1 fluid_density 1 region water "
            "binsize 0.1 0.2 file u",
            r"binsize takes one number \(or three: x y z\), got two",
            id="binsize-2",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u MRF_region rotating_region",
            r"MRF_region is given without MRF_angular_velocity; the MRF needs both",
            id="mrf-no-omega",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u MRF_angular_velocity 3",
            r"MRF_angular_velocity is given without MRF_region; the MRF needs both",
            id="mrf-no-region",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u MRF_region water MRF_angular_velocity 3",
            r"MRF_region 'water' is a block; the MRF region must be a cylinder or a cone",
            id="mrf-block",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u MRF_velocity relative",
            r"MRF_velocity needs MRF_region and MRF_angular_velocity",
            id="mrf-velocity-alone",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u MRF_region rotating_region "
            "MRF_angular_velocity 3 MRF_velocity spinning",
            r"MRF_velocity must be one of absolute, relative, got 'spinning'",
            id="mrf-velocity-bad",
        ),
        pytest.param(
            "fix d all dragforce/field/transient " + BASE + " sequence_file s time_interpolation quadratic",
            r"time_interpolation must be one of linear, cubic, got 'quadratic'",
            id="time-interp-bad",
        ),
        pytest.param(
            "fix d all dragforce/field/transient " + BASE + " sequence_file s extrapolation clamp",
            r"extrapolation must be one of error, hold, got 'clamp'",
            id="extrapolation-bad",
        ),
        pytest.param(
            "fix d all dragforce/field/transient " + BASE + " sequence_file s period 2",
            r"period needs is_periodic_in_time yes",
            id="period-not-periodic",
        ),
        pytest.param(
            "fix d all dragforce/field/transient " + BASE + " sequence_file s is_periodic_in_time yes period -2",
            r"period must be positive, got -2",
            id="period-neg",
        ),
        pytest.param(
            "fix d all dragforce/field Haider_Levenspiel sphericity 1.5 fluid_viscosity 1 fluid_density 1 "
            "region water binsize 0.5 file u",
            r"sphericity must be in \(0, 1\], got 1.5",
            id="sphericity-bad",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE.replace("region water", "region lake") + " file u",
            r"region: unknown region ID 'lake'; defined regions: rotating_region, water",
            id="unknown-region",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE.replace("region water", "region watr") + " file u",
            r"unknown region ID 'watr' \(did you mean 'water'\?\)",
            id="region-typo",
        ),
        pytest.param(
            "fix d all dragforce/field " + BASE + " file u MRF_region fan MRF_angular_velocity 1",
            r"MRF_region: unknown region ID 'fan'; defined regions: rotating_region, water",
            id="unknown-mrf-region",
        ),
    ],
)
def test_fix_errors(text, match):
    with pytest.raises(ScriptError, match=match):
        parse_script(REGIONS + text)


def test_include_is_not_followed_and_the_error_says_so():
    with pytest.raises(
        ScriptError,
        match=r"unknown region ID 'water'; defined regions: none \(flowseq does not read "
        r"'include' files \(line 1\): put the region lines in this script\)",
    ):
        parse_script("include in.regions\nfix d all dragforce/field " + BASE + " file u")


def test_region_must_be_defined_before_the_fix():
    text = "fix d all dragforce/field " + BASE + " file u\nregion water block 0 1 0 1 0 1\n"
    with pytest.raises(
        ScriptError,
        match=r"<script>:1: .*region 'water' is defined only later, at line 2; "
        r"define the region before the fix",
    ):
        parse_script(text)


def test_error_names_script_file_and_line(tmp_path):
    script = tmp_path / "in.drag"
    script.write_text("# setup\n\nregion water block 0 1 0 1 0 1\n" + EXAMPLE_1 + "\n")
    with pytest.raises(ScriptError, match=rf"^{str(script)}:4: fix drag .*missing obligatory keywords: binsize, file"):
        parse_script(script)


def test_scripterror_is_a_valueerror():
    with pytest.raises(ValueError, match="missing obligatory keywords"):
        parse_script(EXAMPLE_1)


# ---------------------------------------------------------------------------
# region lines
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "line, expected",
    [
        pytest.param("region r block -1 1 -2 2 0 3", Block(-1, 1, -2, 2, 0, 3), id="block"),
        pytest.param("region r cylinder x 0.5 -0.5 0.2 0 1", Cylinder("x", 0.5, -0.5, 0.2, 0, 1), id="cylinder"),
        pytest.param("region r cone y 0 0 0.1 0.3 -1 1", Cone("y", 0, 0, 0.1, 0.3, -1, 1), id="cone"),
        pytest.param("region r sphere 1 2 3 0.5", Sphere(1, 2, 3, 0.5), id="sphere"),
        pytest.param("region r block 0 1 0 1 0 1 units box", Block(0, 1, 0, 1, 0, 1), id="units-box"),
        pytest.param("region r block 0 1 0 1 0 1 side in", Block(0, 1, 0, 1, 0, 1), id="side-in"),
        pytest.param("region r sphere 0 0 0 1 side in units box", Sphere(0, 0, 0, 1), id="both"),
        pytest.param("region r block 0 1e0 0 1 0 1 units box side in", Block(0, 1, 0, 1, 0, 1), id="both-rev"),
    ],
)
def test_region_styles(line, expected):
    rc = parse_script(line).regions["r"]
    assert rc.region == expected and rc.unusable is None
    assert rc.style == line.split()[2]


@pytest.mark.parametrize(
    "line, match",
    [
        pytest.param(
            "region r block 0 1 0 1 0 1 side out",
            r"<script>:1: region 'r': 'side out' is not supported \(flowseq applies drag inside a region "
            r"only\); valid: side in, units box",
            id="side-out",
        ),
        pytest.param(
            "region r block 0 1 0 1 0 1 units lattice",
            r"region 'r': 'units lattice' is not supported \(flowseq has no lattice.*valid: side in, units box",
            id="units-lattice",
        ),
        pytest.param(
            "region r block 0 1 0 1 0 1 units meters",
            r"'units meters' is not supported \(unknown value\)",
            id="units-other",
        ),
        pytest.param(
            "region r block 0 1 0 1 0 1 move 1",
            r"unknown region keyword 'move'; valid keywords: side \(in\), "
            r"units \(box\)",
            id="unknown-kw",
        ),
        pytest.param("region r block 0 1 0 1 0 1 side", r"region keyword 'side' needs a value: in", id="no-value"),
        pytest.param(
            "region r block 0 1 0 1 0",
            r"region 'r' \(block\) needs 6 numbers: xlo xhi ylo yhi zlo zhi; got 5",
            id="few-args",
        ),
        pytest.param(
            "region r cone z 0 0 1 0 1", r"needs 7 numbers: axis c1 c2 radlo radhi lo hi; got 6", id="cone-few"
        ),
        pytest.param("region r cylinder w 0 0 1 0 1", r"axis must be x, y or z, got 'w'", id="bad-axis"),
        pytest.param(
            "region r sphere 0 0 zero 1", r"region 'r' \(sphere\) z must be a number .* got 'zero'", id="bad-number"
        ),
        pytest.param(
            "region r block 0 1 0 1 1 0", r"region 'r': Block: zhi \(0\) must be greater than zlo \(1\)", id="inverted"
        ),
        pytest.param("region r sphere 0 0 0 -1", r"region 'r': Sphere: radius must be positive", id="neg-radius"),
        pytest.param("region r", r"the ID or the style is missing", id="short"),
        pytest.param(
            "region r block 0 1 0 1 0 1\nregion r sphere 0 0 0 1",
            r"<script>:2: region ID 'r' is already defined at line 1",
            id="duplicate",
        ),
        pytest.param("region r delete", r"region 'r' cannot be deleted: it is not defined", id="delete-unknown"),
    ],
)
def test_region_errors(line, match):
    with pytest.raises(ScriptError, match=match):
        parse_script(line)


@pytest.mark.parametrize(
    "line, why",
    [
        pytest.param(
            "region w block INF INF 0 1 0 1", r"has the open bound INF for xlo; flowseq needs finite bounds", id="INF"
        ),
        pytest.param("region w block 0 1 0 1 EDGE 1", r"has the open bound EDGE for zlo", id="EDGE"),
        pytest.param("region w cylinder z 0 0 1 -INF 2", r"has the open bound -INF for lo", id="cyl-INF"),
        pytest.param(
            "region w prism 0 1 0 1 0 1 0 0 0",
            r"is of style 'prism', which flowseq cannot use; a "
            r"drag-force region must be one of block, cylinder, cone, sphere",
            id="prism",
        ),
        pytest.param("region w mesh/tet file mesh.vtk scale 1", r"is of style 'mesh/tet'", id="mesh"),
        pytest.param(
            "region w sphere v_x 0 0 1",
            r"uses the variable v_x for x; flowseq does not expand DEM variables",
            id="variable",
        ),
    ],
)
def test_unusable_regions_error_only_when_a_fix_uses_them(line, why):
    # other commands may use such regions: the line alone is fine
    assert parse_script(line).regions["w"].region is None
    text = (
        line + "\nregion water block 0 1 0 1 0 1\nfix d all dragforce/field " + BASE.replace("water", "w") + " file u"
    )
    with pytest.raises(
        ScriptError, match=r"<script>:3: fix d \(dragforce/field\): region 'w': the region \(line 1\) " + why
    ):
        parse_script(text)


def test_region_delete_then_redefine():
    cfg = one_fix(
        "region water block 0 1 0 1 0 1\nregion water delete\nregion water block 0 2 0 2 0 2\n"
        "fix d all dragforce/field " + BASE + " file u\n"
    )
    assert cfg.region == Block(0, 2, 0, 2, 0, 2)


def test_deleted_region_is_unknown():
    with pytest.raises(ScriptError, match=r"unknown region ID 'water'; defined regions: none"):
        parse_script(
            "region water block 0 1 0 1 0 1\nregion water delete\nfix d all dragforce/field " + BASE + " file u"
        )


# ---------------------------------------------------------------------------
# lexing: continuation, comments, quotes, other commands
# ---------------------------------------------------------------------------
def test_continuation_and_comments():
    text = (
        "# a DEM script\n"
        "units si   # ignored command\n"
        "region water block 0 1 &\n"
        "   0 1 0 1 # the tank\n"
        "\n"
        "fix drag all dragforce Schiller_Naumann &\n"
        "    fluid_viscosity 0.0002 fluid_density 1000 &   # water: a comment after '&' still continues\n"
        "    # a comment-only line inside the command is skipped\n"
        "    region water#no space before the comment\n"
        "    binsize 0.5 file u.txt\n"
    )
    # the '#' ended line 9 without '&': the command ends there, line 10 is a command of its own (ignored)
    with pytest.raises(
        ScriptError,
        match=r"<script>:6: fix drag .*missing obligatory keywords: binsize, file.*"
        r"\n    line 6 \(continued to line 9\): fix drag all dragforce",
    ):
        parse_script(text)
    cfg = one_fix(text.replace("water#no space before the comment\n", "water &\n"))
    assert cfg.region == Block(0, 1, 0, 1, 0, 1) and cfg.binsize == 0.5 and cfg.fluid_density == 1000.0
    assert cfg.source.line == 6 and cfg.source.last_line == 10


def test_blank_line_ends_a_continued_command():
    text = "region water block 0 1 0 1 0 1\nfix d all dragforce/field " + BASE + " &\n\nfile u.txt\n"
    with pytest.raises(ScriptError, match=r"<script>:2: fix d .*missing obligatory keyword: file;"):
        parse_script(text)


def test_ampersand_glued_to_last_token():
    cfg = one_fix("region water block 0 1 0 1&\n0 2\nfix d all dragforce/field " + BASE + " file u.txt")
    assert cfg.region == Block(0, 1, 0, 1, 0, 2)


def test_trailing_ampersand_at_end_is_an_error():
    with pytest.raises(ScriptError, match=r"<script>:2: the last line ends in '&' but no line follows"):
        parse_script("units si\nregion water block 0 1 0 1 0 1 &\n")


def test_quoted_file_names(tmp_path):
    cfg = steady("file_coords \"my coords #1.txt\" file_rho 'r.txt'")
    assert cfg.file_coords == tmp_path.resolve() / "my coords #1.txt"
    assert cfg.file_rho == tmp_path.resolve() / "r.txt"


def test_quotes_protect_hash_and_ampersand(tmp_path):
    cfg = one_fix(REGIONS + "fix d all dragforce/field " + BASE + ' file "u&" file_coords a"#b"c.txt#comment\n')
    assert cfg.file.name == "u&"
    assert cfg.file_coords.name == "a#bc.txt"
    # '#' right after a quoted part still starts a comment
    cfg = one_fix(REGIONS + "fix d all dragforce/field " + BASE + ' file "u.txt"# file_coords c.txt\n')
    assert cfg.file.name == "u.txt" and cfg.file_coords is None


def test_lone_ampersand_line():
    cfg = one_fix("region water block 0 1 0 1 0 1\nfix d all dragforce/field " + BASE + " &\n&\n  file u.txt\n")
    assert cfg.file.name == "u.txt" and cfg.source.last_line == 4


def test_unterminated_quote():
    with pytest.raises(ScriptError, match=r"<script>:3: unterminated quote \""):
        steady('file_coords "oops')


def test_other_commands_ignored():
    cfg = one_fix(
        "atom_style granular\nfix grav all gravity 9.81 vector 0 0 -1\nfix integr all nve/sphere\n"
        "region water block 0 1 0 1 0 1\nrun 1000\nfix d all dragforce/field " + BASE + " file u\n"
    )
    assert cfg.fix_id == "d"


def test_unfix_and_replaced_fix():
    fixes = parse_script(
        "region water block 0 1 0 1 0 1\n"
        "fix a all dragforce/field " + BASE + " file u1\n"
        "fix b all dragforce/field " + BASE + " file u2\n"
        "unfix a\n"
        "fix b all dragforce/field " + BASE + " file u3 attenuate 0.5\n"
    ).fixes
    assert list(fixes) == ["b"]
    assert fixes["b"].file.name == "u3" and fixes["b"].attenuate == 0.5


def test_several_fixes_in_order():
    fixes = parse_script(
        REGIONS
        + "fix z all dragforce/field "
        + BASE
        + " file u1\nfix a all dragforce/field/transient "
        + BASE
        + " sequence_file s\n"
    ).fixes
    assert list(fixes) == ["z", "a"] and fixes["a"].transient and not fixes["z"].transient


# ---------------------------------------------------------------------------
# input rules and paths
# ---------------------------------------------------------------------------
def test_relative_paths_resolve_against_script_folder(tmp_path):
    sub = tmp_path / "case"
    sub.mkdir()
    script = sub / "in.drag"
    script.write_text(
        REGIONS + f"fix d all dragforce/field {BASE} file u.txt file_coords out/c.txt "
        f"file_rho ../data/rho.txt MRF_region rotating_region MRF_angular_velocity 1\n"
        f"fix t all dragforce/field/transient {BASE} sequence_file {tmp_path / 'abs' / 'seq.txt'}\n"
    )
    for given in (script, str(script)):
        fixes = parse_script(given).fixes
        d, t = fixes["d"], fixes["t"]
        assert d.file == sub.resolve() / "u.txt"
        assert d.file_coords == sub.resolve() / "out" / "c.txt"
        assert d.file_rho.resolve() == (tmp_path / "data" / "rho.txt").resolve()
        assert t.sequence_file == tmp_path / "abs" / "seq.txt"  # absolute: as given
        assert d.source.name == str(script)


def test_text_resolves_against_current_folder(tmp_path, monkeypatch):
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)
    assert steady().file == other.resolve() / "u.txt"


def test_str_rule_text_vs_path(tmp_path):
    (tmp_path / "in.drag").write_text(REGIONS + f"fix d all dragforce/field {BASE} file u.txt\n")
    # an existing file's name (no newline) is that file, relative to the current folder
    assert "d" in parse_script("in.drag").fixes
    # a str with a newline is always text, even if a file of that name exists
    assert parse_script("in.drag\n").fixes == {}


def test_from_script_with_nothing_to_do():
    with pytest.raises(
        ScriptError,
        match=r"<script>: no 'fix ID group-ID dragforce/field \.\.\.' or "
        r"'dragforce/field/transient' line found \(the string was read as script "
        r"text: no file 'missing.in' exists\)",
    ):
        from_script("missing.in")
    with pytest.raises(ScriptError, match=r"<script>: no 'fix ID group-ID dragforce/field"):
        from_script("units si\nfix grav all gravity 9.81 vector 0 0 -1\n")


def test_from_script_bad_inputs(tmp_path):
    with pytest.raises(ScriptError, match=r"script file .*nope.in does not exist"):
        from_script(tmp_path / "nope.in")
    with pytest.raises(ScriptError, match=r"from_script takes script text, a path string or a pathlib.Path, got int"):
        from_script(3)


def test_build_takes_a_fixconfig():
    with pytest.raises(ScriptError, match=r"build takes a FixConfig \(from parse_script\), got str"):
        build("fix d all dragforce/field")


def test_fixconfig_is_frozen():
    cfg = steady()
    with pytest.raises(AttributeError):
        cfg.attenuate = 2.0


# ---------------------------------------------------------------------------
# build errors that need only the grid and the io dispatch
# ---------------------------------------------------------------------------
def test_build_grid_error_names_line_and_keeps_type():
    cfg = one_fix(
        REGIONS + "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1 fluid_density 1 "
        "region water binsize 1e-4 file u.txt\n"
    )
    with pytest.raises(
        ScriptError,
        match=r"<script>:3: fix d \(dragforce/field\): binsize 0.0001 gives .* cells, more "
        r"than the limit",
    ) as info:
        build(cfg)
    assert isinstance(info.value, GridError)


def test_build_missing_field_file_names_line_and_file(tmp_path):
    cfg = steady()
    with pytest.raises(ScriptError, match=r"<script>:3: fix d \(dragforce/field\): .*u.txt: no such file") as info:
        build(cfg)
    assert isinstance(info.value, FieldFileError)


# ---------------------------------------------------------------------------
# end to end (needs io.text, drag, force, sequence)
# ---------------------------------------------------------------------------
def _placeholder_skip(exc: NotImplementedError):
    pytest.skip(f"a module from_script builds on is still a placeholder: NotImplementedError({exc})")


def _write_field(path: Path, grid: Grid, u, rho=None):
    """A DEM text field file: one line per cell centre; ``u(points) -> (N, 3)``."""
    pts = grid.center_points()
    vel = np.asarray(u(pts), dtype=float)
    cols = [pts, vel]
    header = "x y z U_x U_y U_z"
    if rho is not None:
        cols.append(np.asarray(rho(pts), dtype=float)[:, None])
        header += " rho_fluid"
    np.savetxt(path, np.hstack(cols), header=header, comments="", fmt="%.17g")


def _write_rho(path: Path, grid: Grid, value: float):
    pts = grid.center_points()
    np.savetxt(
        path, np.hstack([pts, np.full((len(pts), 1), value)]), header="x y z rho_fluid", comments="", fmt="%.17g"
    )


def _sn_force(u_rel: np.ndarray, r: float, nu: float, rho: float) -> np.ndarray:
    """Schiller-Naumann drag by hand (the page's formula)."""
    speed = np.linalg.norm(u_rel)
    re = speed * 2 * r / nu
    cd = max(0.44, 24 / re * (1 + 0.15 * re**0.687))
    return 0.5 * rho * cd * math.pi * r * r * speed * u_rel


GRID = Grid.from_region(Block(0, 1, 0, 1, 0, 1), 0.5)  # 2 x 2 x 2


def _linear_u(p):
    return np.stack([1.0 + 2.0 * p[:, 0], np.zeros(len(p)), np.zeros(len(p))], axis=1)


def test_build_example_1_completed_end_to_end(tmp_path):
    case = tmp_path / "case"
    case.mkdir()
    _write_field(case / "u.txt", GRID, _linear_u)
    script = case / "in.drag"
    script.write_text("region water block 0 1 0 1 0 1\n" + EXAMPLE_1 + " binsize 0.5 file u.txt interpolateRun no\n")
    try:
        drags = from_script(script)
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    assert list(drags) == ["drag"] and isinstance(drags["drag"], flowseq.DragForce)
    drag = drags["drag"]
    assert isinstance(drag.model, flowseq.SchillerNaumann)
    assert (drag.model.fluid_viscosity, drag.model.fluid_density) == (0.0002, 1000.0)
    assert drag.region == Block(0, 1, 0, 1, 0, 1) and drag.grid == GRID and drag.grid.shape == (2, 2, 2)
    assert drag.attenuate == 1.0 and drag.interpolate_run is False
    assert drag.check_mesh is False and drag.use_density_field is False and not drag.mrf
    # bin values (interpolateRun no): the x-centres 0.25, 0.75 give U_x = 1.5, 2.5 -> a 2-bin grid along x
    pos = np.array([[0.1, 0.3, 0.6], [0.9, 0.7, 0.2], [0.6, 0.1, 0.9]])
    u = drag.fluid_velocity(pos, time=0.0)
    np.testing.assert_allclose(u[:, 0], [1.5, 2.5, 2.5])
    np.testing.assert_allclose(u[:, 1:], 0.0)
    v = np.zeros((3, 3))
    r = np.full(3, 1e-3)
    f = drag.compute(pos, v, r, time=0.0)
    for k in range(3):
        np.testing.assert_allclose(f[k], _sn_force(u[k] - v[k], 1e-3, 0.0002, 1000.0), rtol=1e-10)
    # outside the region: exactly zero
    np.testing.assert_array_equal(drag.compute(np.array([[2.0, 0.5, 0.5]]), np.zeros((1, 3)), [1e-3], time=0.0), 0.0)


def test_build_keywords_change_the_force(tmp_path):
    _write_field(tmp_path / "u.txt", GRID, _linear_u)
    _write_rho(tmp_path / "rho.txt", GRID, 500.0)
    text = (
        "region water block 0 1 0 1 0 1\nregion ball sphere 0.5 0.5 0.5 0.5\n"
        "fix lin all dragforce/field Schiller_Naumann fluid_viscosity 0.0002 fluid_density 1000 region water "
        "binsize 0.5 file u.txt\n"
        "fix att all dragforce/field Schiller_Naumann fluid_viscosity 0.0002 fluid_density 1000 region water "
        "binsize 0.5 file u.txt attenuate 0.5 interpolateRun no\n"
        "fix rho all dragforce/field const_Cd Cd 0.5 fluid_viscosity 0.0002 region ball binsize 0.5 file u.txt "
        "use_density_field yes file_rho rho.txt interpolateRun no\n"
    )
    try:
        drags = from_script(text)
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    v, r = np.zeros((1, 3)), np.array([1e-3])
    mid = np.array([[0.5, 0.5, 0.5]])  # midway between the x-centres 0.25 and 0.75: trilinear gives 2.0
    pos = np.array([[0.6, 0.5, 0.5]])  # in the second x-bin: its value is 2.5 (trilinear would give 2.2)
    np.testing.assert_allclose(drags["lin"].fluid_velocity(mid, time=0.0)[0], [2.0, 0, 0])
    np.testing.assert_allclose(drags["lin"].fluid_velocity(pos, time=0.0)[0], [2.2, 0, 0])
    np.testing.assert_allclose(drags["att"].fluid_velocity(pos, time=0.0)[0], [2.5, 0, 0])
    np.testing.assert_allclose(
        drags["att"].compute(pos, v, r, time=0.0)[0],
        0.5 * _sn_force(np.array([2.5, 0, 0]), 1e-3, 0.0002, 1000.0),
        rtol=1e-10,
    )
    # const_Cd with the density field: F = 0.5 rho Cd pi r^2 |u| u
    np.testing.assert_allclose(
        drags["rho"].compute(pos, v, r, time=0.0)[0], [0.5 * 500.0 * 0.5 * math.pi * 1e-6 * 2.5 * 2.5, 0, 0], rtol=1e-10
    )
    # the sphere region: a corner of its box is outside the sphere -> zero
    corner = np.array([[0.05, 0.05, 0.05]])
    np.testing.assert_array_equal(drags["rho"].compute(corner, v, r, time=0.0), 0.0)


@pytest.mark.parametrize("keyword", ["regular_mesh no", "interpolate yes"])
def test_scattered_points_are_averaged(tmp_path, keyword):
    # two points per bin, U_x = 1 and 3: exact mode refuses this file, averaging gives 2
    c = GRID.center_points()
    pts = np.vstack([c - 0.1, c + 0.1])
    ux = np.r_[np.full(len(c), 1.0), np.full(len(c), 3.0)]
    data = np.column_stack([pts, ux, np.zeros_like(ux), np.zeros_like(ux)])
    np.savetxt(tmp_path / "u.txt", data, header="x y z U_x U_y U_z", comments="", fmt="%.17g")
    try:
        drag = build(steady(keyword + " interpolateRun no"))
        with pytest.raises(ScriptError, match=r"<script>:3: fix d \(dragforce/field\): .*u.txt"):
            build(steady())
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    np.testing.assert_allclose(drag.fluid_velocity(np.array([[0.3, 0.6, 0.8]]), time=0.0), [[2.0, 0, 0]])


def test_check_mesh_end_to_end(tmp_path):
    _write_field(tmp_path / "u.txt", GRID, _linear_u)
    try:
        drag = build(steady("check_mesh yes"))
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    pos, v = np.array([[0.5, 0.5, 0.5]]), np.zeros((1, 3))
    drag.compute(pos, v, [0.2], time=0.0)  # diameter 0.4 < bin 0.5: fine
    with pytest.raises(flowseq.errors.MeshCheckError, match=r"0\.6"):
        drag.compute(pos, v, [0.3], time=0.0)  # diameter 0.6 > bin 0.5


def test_file_rho_without_use_density_field_warns(tmp_path):
    _write_field(tmp_path / "u.txt", GRID, _linear_u)
    _write_rho(tmp_path / "rho.txt", GRID, 500.0)
    cfg = steady("file_rho rho.txt")
    try:
        with pytest.warns(
            FlowseqWarning,
            match=r"<script>:3: fix d: file_rho is ignored because use_density_field is "
            r"no \(the constant fluid_density 1000 is used\)",
        ):
            build(cfg)
    except NotImplementedError as exc:
        _placeholder_skip(exc)


def test_file_coords_written_and_overwritten(tmp_path):
    _write_field(tmp_path / "u.txt", GRID, _linear_u)
    (tmp_path / "c.txt").write_text("old content\n")
    cfg = steady("file_coords c.txt")
    try:
        build(cfg)
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    rows = np.loadtxt(tmp_path / "c.txt", skiprows=1)
    assert (tmp_path / "c.txt").read_text().split("\n")[0].split() == ["x", "y", "z"]
    np.testing.assert_allclose(rows, GRID.center_points())


def test_file_coords_without_file_writes_then_errors(tmp_path):
    cfg = one_fix(REGIONS + "fix d all dragforce/field " + BASE + " file_coords coords.txt\n")
    assert cfg.file is None and cfg.file_coords == tmp_path.resolve() / "coords.txt"
    try:
        with pytest.raises(
            ScriptError,
            match=r"<script>:3: fix d \(dragforce/field\): missing obligatory keyword: file\. "
            r"The grid's coordinates \(2 x 2 x 2 cells.*\) were written to .*coords.txt: "
            r"fill in the values and give that file as 'file'",
        ):
            from_script(REGIONS + "fix d all dragforce/field " + BASE + " file_coords coords.txt\n")
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    np.testing.assert_allclose(np.loadtxt(tmp_path / "coords.txt", skiprows=1), GRID.center_points())


def test_file_coords_without_file_and_file_rho(tmp_path):
    text = REGIONS + "fix d all dragforce/field " + BASE + " use_density_field yes file_coords coords.txt\n"
    try:
        with pytest.raises(ScriptError, match=r"missing obligatory keyword: file, file_rho\. The grid's coordinates"):
            from_script(text)
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    assert (tmp_path / "coords.txt").exists()


def test_build_transient_end_to_end(tmp_path):
    _write_field(tmp_path / "u0.txt", GRID, lambda p: np.tile([1.0, 0, 0], (len(p), 1)))
    _write_field(tmp_path / "u1.txt", GRID, lambda p: np.tile([3.0, 0, 0], (len(p), 1)))
    (tmp_path / "seq.txt").write_text("0.0 u0.txt\n1.0 u1.txt\n")
    text = REGIONS + (
        "fix lin all dragforce/field/transient " + BASE + " sequence_file seq.txt\n"
        "fix per all dragforce/field/transient " + BASE + " sequence_file seq.txt is_periodic_in_time yes period 2\n"
    )
    try:
        drags = from_script(text)
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    pos = np.array([[0.3, 0.3, 0.3]])
    np.testing.assert_allclose(drags["lin"].fluid_velocity(pos, time=0.25)[0], [1.5, 0, 0])
    # period 2: over (1, 2) the last frame blends back into the first; t = 1.5 -> 2.0; t = 2.25 wraps to 0.25
    np.testing.assert_allclose(drags["per"].fluid_velocity(pos, time=1.5)[0], [2.0, 0, 0])
    np.testing.assert_allclose(drags["per"].fluid_velocity(pos, time=2.25)[0], [1.5, 0, 0])
    with pytest.raises(flowseq.FlowseqError, match=r"1\.5"):
        drags["lin"].fluid_velocity(pos, time=1.5)


def test_build_transient_with_density_from_the_sequence(tmp_path):
    for k, (u, rho) in enumerate([(1.0, 500.0), (3.0, 1500.0)]):
        _write_field(tmp_path / f"u{k}.txt", GRID, lambda p, u=u: np.tile([u, 0, 0], (len(p), 1)))
        _write_rho(tmp_path / f"r{k}.txt", GRID, rho)
    (tmp_path / "seq.txt").write_text("0.0 u0.txt r0.txt\n1.0 u1.txt r1.txt\n")
    text = REGIONS + (
        "fix d all dragforce/field/transient const_Cd Cd 0.5 fluid_viscosity 0.0002 region water "
        "binsize 0.5 use_density_field yes sequence_file seq.txt\n"
    )
    try:
        drag = from_script(text)["d"]
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    pos, v, r = np.array([[0.3, 0.3, 0.3]]), np.zeros((1, 3)), np.array([1e-3])
    # t = 0.5: U = 2, rho = 1000 -> F = 0.5 rho Cd pi r^2 |U| U
    np.testing.assert_allclose(
        drag.compute(pos, v, r, time=0.5)[0], [0.5 * 1000.0 * 0.5 * math.pi * 1e-6 * 4.0, 0, 0], rtol=1e-10
    )


def test_build_mrf_end_to_end(tmp_path):
    _write_field(tmp_path / "u.txt", GRID, lambda p: np.tile([1.0, 0, 0], (len(p), 1)))
    text = REGIONS + EXAMPLE_2 + " binsize 0.5 file u.txt\n"
    try:
        drag = from_script(text)["drag"]
    except NotImplementedError as exc:
        _placeholder_skip(exc)
    inside, outside = [0.55, 0.5, 0.5], [0.05, 0.05, 0.5]  # the cylinder: axis z at (0.5, 0.5), radius 0.25
    pos = np.array([inside, outside])
    # omega = 1: at t = pi/2 the uniform field inside has turned by 90 degrees about +z
    u = drag.fluid_velocity(pos, time=math.pi / 2)
    np.testing.assert_allclose(u, [[0, 1, 0], [1, 0, 0]], atol=1e-12)


# ---------------------------------------------------------------------------
# the keyword table and the drag-law registry
# ---------------------------------------------------------------------------
def test_page_keywords_in_the_page_order():
    # the reference page's keywords, per style, as listed there (Cd only for const_Cd)
    assert PAGE_KEYWORDS[STEADY] == (
        "fluid_viscosity",
        "fluid_density",
        "Cd",
        "region",
        "binsize",
        "check_mesh",
        "regular_mesh",
        "file",
        "file_coords",
        "use_density_field",
        "file_rho",
        "interpolate",
        "interpolateRun",
        "attenuate",
        "MRF_region",
        "MRF_angular_velocity",
    )
    assert PAGE_KEYWORDS[TRANSIENT] == (
        "fluid_viscosity",
        "fluid_density",
        "Cd",
        "region",
        "binsize",
        "check_mesh",
        "regular_mesh",
        "file_coords",
        "use_density_field",
        "interpolate",
        "interpolateRun",
        "attenuate",
        "MRF_region",
        "MRF_angular_velocity",
        "sequence_file",
        "is_periodic_in_time",
    )
    assert flowseq.script.EXTENSION_KEYWORDS == {
        STEADY: ("sphericity", "MRF_velocity"),
        TRANSIENT: ("sphericity", "MRF_velocity", "time_interpolation", "period", "extrapolation"),
    }


def test_keyword_table_fills_fixconfig_with_its_defaults():
    import dataclasses

    from flowseq.script import KEYWORDS

    fields = {f.name: f for f in dataclasses.fields(FixConfig)}
    for kw in KEYWORDS:
        attrs = (kw.attr, kw.attr + "_id") if kw.kind == "region" else (kw.attr,)
        assert all(a in fields for a in attrs), kw.name
        default = fields[kw.attr].default
        if default is not dataclasses.MISSING:
            assert default == kw.default, kw.name
    # the page's defaults, written independently
    cfg = steady()
    assert (cfg.check_mesh, cfg.regular_mesh, cfg.use_density_field, cfg.interpolate, cfg.interpolate_run) == (
        False,
        True,
        False,
        False,
        True,
    )
    assert (cfg.attenuate, cfg.sphericity, cfg.mrf_velocity) == (1.0, 1.0, "absolute")


def test_keyword_table_targets_are_real_options():
    import inspect

    from flowseq.drag import law_from_options
    from flowseq.io import read_field, write_coords
    from flowseq.mrf import MRF
    from flowseq.script import KEYWORDS
    from flowseq.sequence import open_sequence

    targets = {
        "law": law_from_options,
        "Grid": Grid.from_region,
        "write_coords": write_coords,
        "read_field": read_field,
        "open_sequence": open_sequence,
        "MRF": MRF,
        "DragForce": flowseq.DragForce,
    }
    for kw in KEYWORDS:
        assert kw.to, kw.name
        for target in kw.to:
            owner, _, option = target.partition(".")
            assert option in inspect.signature(targets[owner]).parameters, target


@pytest.mark.parametrize("law", ["Schiller_Naumann", "const_Cd", "Stokes", "Dallavalle", "Haider_Levenspiel"])
def test_every_registry_law_builds(tmp_path, law):
    from flowseq.drag import DRAG_LAWS

    _write_field(tmp_path / "u.txt", GRID, _linear_u)
    words = {"const_Cd": "Cd 0.4", "Haider_Levenspiel": "sphericity 0.7"}.get(law, "")
    cfg = steady(law=f"{law} {words} fluid_viscosity 0.0002 fluid_density 1000 region water binsize 0.5")
    model = build(cfg).model
    assert type(model) is DRAG_LAWS[law]
    assert (model.fluid_viscosity, model.fluid_density) == (0.0002, 1000.0)
    if law == "const_Cd":
        assert model.cd_value == 0.4
    if law == "Haider_Levenspiel":
        assert model.sphericity == 0.7


def test_sphericity_default_reaches_the_law(tmp_path):
    _write_field(tmp_path / "u.txt", GRID, _linear_u)
    model = build(
        steady(law="Haider_Levenspiel fluid_viscosity 0.0002 fluid_density 1000 region water binsize 0.5")
    ).model
    assert model == flowseq.HaiderLevenspiel(fluid_viscosity=0.0002, fluid_density=1000.0, sphericity=1.0)
