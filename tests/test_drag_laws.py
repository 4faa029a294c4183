"""Drag laws: Cd against published formulas/values, limits, kernel twins, errors."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from flowseq import ConstantCd, Dallavalle, DragLaw, FlowseqError, HaiderLevenspiel, SchillerNaumann, Stokes
from flowseq.drag import law_from_options
from flowseq.kernels import laws as K

RE = np.array([1e-3, 0.1, 1.0, 10.0, 100.0, 500.0, 1000.0, 1e4, 1e5])


# -- independent formulas, written from the papers -------------------------


def sn_formula(re):
    """Schiller & Naumann (1933), capped at 0.44 as on the DEM page."""
    return max(0.44, 24.0 / re * (1.0 + 0.15 * re**0.687))


def dallavalle_formula(re):
    """Dallavalle (1948): Cd = (0.63 + 4.8 / sqrt(Re))^2."""
    return (0.63 + 4.8 / math.sqrt(re)) ** 2


def hl_formula(re, phi):
    """Haider & Levenspiel (1989) eq. 10 with the four coefficients of eq. 10a-d."""
    a = math.exp(2.3288 - 6.4581 * phi + 2.4486 * phi * phi)
    b = 0.0964 + 0.5565 * phi
    c = math.exp(4.905 - 13.8944 * phi + 18.4222 * phi * phi - 10.2599 * phi**3)
    d = math.exp(1.4681 + 12.2584 * phi - 20.7322 * phi * phi + 15.8855 * phi**3)
    return 24.0 / re * (1.0 + a * re**b) + c / (1.0 + d / re)


def clift_standard_curve(re):
    """Standard drag curve of a sphere, Clift, Grace & Weber (1978) Table 5.2."""
    w = math.log10(re)
    if re < 0.01:
        return 24.0 / re + 3.0 / 16.0
    if re < 20:
        return 24.0 / re * (1 + 0.1315 * re ** (0.82 - 0.05 * w))
    if re < 260:
        return 24.0 / re * (1 + 0.1935 * re**0.6305)
    if re < 1500:
        return 10 ** (1.6435 - 1.1242 * w + 0.1558 * w * w)
    if re < 12000:
        return 10 ** (-2.4571 + 2.5558 * w - 0.9295 * w * w + 0.1049 * w**3)
    if re < 44000:
        return 10 ** (-1.9181 + 0.6370 * w - 0.0636 * w * w)
    return 10 ** (-4.3390 + 1.5809 * w - 0.1546 * w * w)


# -- published / hand-computed values --------------------------------------


@pytest.mark.parametrize(
    "re, cd",
    [
        pytest.param(0.1, 247.40, id="Re=0.1"),  # 240 (1 + 0.15 * 0.1^0.687)
        pytest.param(1.0, 27.60, id="Re=1"),  # 24 * 1.15
        pytest.param(10.0, 4.1511, id="Re=10"),
        pytest.param(100.0, 1.0917, id="Re=100"),
        pytest.param(1000.0, 0.44, id="Re=1000-capped"),  # formula alone: 0.4383 < 0.44
        pytest.param(1e5, 0.44, id="Re=1e5-capped"),
    ],
)
def test_schiller_naumann_values(re, cd):
    law = SchillerNaumann(1e-6, 1000.0)
    assert law.cd(re) == pytest.approx(cd, rel=2e-4)
    assert law.cd(re) == pytest.approx(sn_formula(re), rel=1e-13)


def test_schiller_naumann_formula_over_range():
    law = SchillerNaumann(1e-6, 1000.0)
    np.testing.assert_allclose(law.cd(RE), [sn_formula(r) for r in RE], rtol=1e-13)


@pytest.mark.parametrize(
    "re, cd",
    [
        pytest.param(1.0, 29.4849, id="Re=1"),  # (0.63 + 4.8)^2
        pytest.param(100.0, 1.2321, id="Re=100"),  # (0.63 + 0.48)^2
        pytest.param(1e4, 0.459684, id="Re=1e4"),  # (0.63 + 0.048)^2
    ],
)
def test_dallavalle_values(re, cd):
    law = Dallavalle(fluid_viscosity=1e-6, fluid_density=1.2)
    assert law.cd(re) == pytest.approx(cd, rel=1e-12)
    np.testing.assert_allclose(law.cd(RE), [dallavalle_formula(r) for r in RE], rtol=1e-13)


def test_stokes_values():
    law = Stokes(fluid_viscosity=1e-6, fluid_density=1.0)
    np.testing.assert_allclose(law.cd(RE), 24.0 / RE, rtol=1e-15)
    assert law.cd(0.1) == pytest.approx(240.0)


def test_constant_cd_values():
    law = ConstantCd(0.47, fluid_viscosity=1e-6, fluid_density=1.0)
    np.testing.assert_array_equal(law.cd(RE), 0.47)
    assert law.cd(0.0) == 0.47


def test_haider_levenspiel_sphere_coefficients():
    """Eq. 10a-d at phi = 1, evaluated by hand to 4 digits."""
    law = HaiderLevenspiel(fluid_viscosity=1e-6, fluid_density=1.0)
    assert (law.A, law.B, law.C, law.D) == pytest.approx((0.1862, 0.6529, 0.4373, 7185.0), rel=3e-4)
    assert law.newton_cd == pytest.approx(0.4373, rel=1e-4)


@pytest.mark.parametrize("phi", [1.0, 0.906, 0.6, 0.23])
def test_haider_levenspiel_formula(phi):
    law = HaiderLevenspiel(1e-6, 1.0, sphericity=phi)
    np.testing.assert_allclose(law.cd(RE), [hl_formula(r, phi) for r in RE], rtol=1e-13)


def test_haider_levenspiel_sphere_against_standard_drag_curve():
    """phi = 1 against the standard drag curve (Clift et al. 1978) and HL's sphere-only eq. 11."""
    law = HaiderLevenspiel(1e-6, 1.0)
    for re in [0.1, 1.0, 10.0, 100.0, 1000.0, 1e4, 1e5]:
        assert law.cd(re) == pytest.approx(clift_standard_curve(re), rel=0.09), re
        eq11 = 24.0 / re * (1 + 0.1806 * re**0.6459) + 0.4251 / (1 + 6880.95 / re)
        assert law.cd(re) == pytest.approx(eq11, rel=0.07), re
    # Stokes regime: HL tends to 24/Re
    assert law.cd(1e-4) == pytest.approx(24.0 / 1e-4, rel=1e-3)


def test_haider_levenspiel_less_spherical_drags_more():
    cds = [HaiderLevenspiel(1e-6, 1.0, sphericity=p).cd(100.0) for p in (1.0, 0.8, 0.6, 0.4)]
    assert all(a < b for a, b in zip(cds, cds[1:]))


@pytest.mark.parametrize(
    "law, newton",
    [
        pytest.param(SchillerNaumann(), 0.44, id="SN"),
        pytest.param(Dallavalle(), 0.3969, id="Dallavalle"),
        pytest.param(HaiderLevenspiel(), hl_formula(1e300, 1.0), id="HL"),
        pytest.param(ConstantCd(1.2), 1.2, id="const"),
        pytest.param(Stokes(), 0.0, id="Stokes"),
    ],
)
def test_newton_limit_and_zero(law, newton):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert law.cd(np.inf) == pytest.approx(newton, rel=1e-12)
        assert law.newton_cd == pytest.approx(newton, rel=1e-12)
        assert K.newton_cd(law.kernel_code, law.kernel_params) == pytest.approx(newton, rel=1e-12)
        cd0 = law.cd(np.array([0.0]))
        if isinstance(law, ConstantCd):
            assert cd0[0] == 1.2
        else:
            assert cd0[0] == np.inf
        # Cd * Re stays finite at Re = 0
        assert np.isfinite(law.cd_times_re(0.0))


@pytest.mark.parametrize(
    "law",
    [SchillerNaumann(), ConstantCd(0.7), Stokes(), Dallavalle(), HaiderLevenspiel(sphericity=0.7)],
    ids=lambda law: type(law).__name__,
)
def test_kernel_cd_times_re_matches_numpy(law):
    re = np.concatenate([[0.0], np.logspace(-6, 6, 50)])
    out = np.empty_like(re)
    K.cd_times_re_array(law.kernel_code, law.kernel_params, re, out)
    np.testing.assert_allclose(out, law.cd_times_re(re), rtol=1e-13)
    np.testing.assert_allclose(out[1:] / re[1:], law.cd(re[1:]), rtol=1e-13)


def test_cd_keeps_shape():
    law = SchillerNaumann()
    assert law.cd(np.ones((2, 3))).shape == (2, 3)
    assert law.cd(5.0).shape == ()


def test_every_law_accepts_the_keywords():
    for cls in (SchillerNaumann, Stokes, Dallavalle, HaiderLevenspiel):
        law = cls(fluid_viscosity=2e-4, fluid_density=1000.0)
        assert isinstance(law, DragLaw)
        assert (law.fluid_viscosity, law.fluid_density) == (2e-4, 1000.0)
    law = ConstantCd(0.5, fluid_viscosity=2e-4, fluid_density=1000.0)
    assert (law.cd_value, law.fluid_viscosity, law.fluid_density) == (0.5, 2e-4, 1000.0)
    assert SchillerNaumann().fluid_density == 0.0 and SchillerNaumann().fluid_viscosity == 0.0


def test_repr_and_equality():
    assert (
        repr(HaiderLevenspiel(1e-3, 2.0, 0.5))
        == "HaiderLevenspiel(fluid_viscosity=0.001, fluid_density=2.0, sphericity=0.5)"
    )
    assert ConstantCd(0.5, 1e-3, 1.0) == ConstantCd(0.5, 1e-3, 1.0)
    assert ConstantCd(0.5, 1e-3, 1.0) != ConstantCd(0.6, 1e-3, 1.0)


# -- errors ------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, match",
    [
        pytest.param(
            lambda: SchillerNaumann(-1e-3, 1000.0),
            r"SchillerNaumann: fluid_viscosity must be a finite number >= 0, got -0\.001",
            id="neg-visc",
        ),
        pytest.param(
            lambda: Stokes(1e-3, -5.0), r"Stokes: fluid_density must be a finite number >= 0, got -5\.0", id="neg-rho"
        ),
        pytest.param(
            lambda: Dallavalle(float("nan"), 1.0),
            r"Dallavalle: fluid_viscosity must be a finite number >= 0, got nan",
            id="nan-visc",
        ),
        pytest.param(lambda: ConstantCd(-0.1), r"ConstantCd: cd must be a finite number >= 0, got -0\.1", id="neg-cd"),
        pytest.param(
            lambda: SchillerNaumann("water", 1.0), r"fluid_viscosity must be a number, got 'water'", id="not-number"
        ),
        pytest.param(lambda: HaiderLevenspiel(sphericity=1.5), r"sphericity must be in \(0, 1\], got 1\.5", id="phi>1"),
        pytest.param(lambda: HaiderLevenspiel(sphericity=0.0), r"sphericity must be in \(0, 1\], got 0\.0", id="phi=0"),
        pytest.param(
            lambda: SchillerNaumann().cd([1.0, -2.0]),
            r"Reynolds numbers must be >= 0, got -2\.0 at index 1",
            id="neg-re",
        ),
    ],
)
def test_errors(make, match):
    with pytest.raises(FlowseqError, match=match):
        make()


# -- law_from_options ----------------------------------------------------------


@pytest.mark.parametrize(
    "name, cls",
    [
        ("Schiller_Naumann", SchillerNaumann),
        ("schiller-naumann", SchillerNaumann),
        ("const_Cd", ConstantCd),
        ("stokes", Stokes),
        ("Dallavalle", Dallavalle),
        ("haider_levenspiel", HaiderLevenspiel),
    ],
)
def test_law_from_options_names(name, cls):
    cd = 0.5 if cls is ConstantCd else None
    law = law_from_options(name, cd=cd, fluid_viscosity=2e-4, fluid_density=1000.0)
    assert type(law) is cls
    assert (law.fluid_viscosity, law.fluid_density) == (2e-4, 1000.0)


def test_law_from_options_values():
    assert law_from_options("const_Cd", cd=0.3).cd_value == 0.3
    assert law_from_options("haider_levenspiel", sphericity=0.5).sphericity == 0.5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        pytest.param(
            dict(name="Newton"),
            r"unknown drag law 'Newton'; choose one of Schiller_Naumann, const_Cd, stokes, dallavalle, haider_levenspiel",
            id="unknown",
        ),
        pytest.param(dict(name="const_Cd"), r"drag law 'const_Cd' needs a drag coefficient: give cd", id="no-cd"),
        pytest.param(dict(name="Schiller_Naumann", cd=0.4), r"cd=0\.4 only applies to const_Cd", id="cd-for-sn"),
        pytest.param(
            dict(name="stokes", sphericity=0.5), r"sphericity only applies to haider_levenspiel", id="phi-for-stokes"
        ),
        pytest.param(
            dict(name="stokes", fluid_viscosity=-1.0),
            r"Stokes: fluid_viscosity must be a finite number >= 0, got -1\.0",
            id="neg",
        ),
    ],
)
def test_law_from_options_errors(kwargs, match):
    with pytest.raises(FlowseqError, match=match):
        law_from_options(**kwargs)


# -- the drag-law registry ----------------------------------------------------


def test_registry_names_and_classes():
    from flowseq.drag import DRAG_LAWS, LAW_CHOICES, LAW_NAMES, PAGE_LAWS, law_parameters

    # the names a DEM script writes, the page's first
    assert DRAG_LAWS == {
        "Schiller_Naumann": SchillerNaumann,
        "const_Cd": ConstantCd,
        "Stokes": Stokes,
        "Dallavalle": Dallavalle,
        "Haider_Levenspiel": HaiderLevenspiel,
    }
    assert PAGE_LAWS == ("Schiller_Naumann", "const_Cd")
    # the command line's table is derived from it, with the alias constant_cd
    assert LAW_NAMES == {
        "schiller_naumann": SchillerNaumann,
        "const_cd": ConstantCd,
        "constant_cd": ConstantCd,
        "stokes": Stokes,
        "dallavalle": Dallavalle,
        "haider_levenspiel": HaiderLevenspiel,
    }
    assert LAW_CHOICES == ("Schiller_Naumann", "const_Cd", "stokes", "dallavalle", "haider_levenspiel")
    assert law_parameters("const_Cd") == {"cd": True}
    assert law_parameters("Haider_Levenspiel") == {"sphericity": False}
    assert all(law_parameters(n) == {} for n in ("Schiller_Naumann", "Stokes", "Dallavalle"))


@pytest.mark.parametrize(
    "spelling", [str, str.lower, str.upper, lambda n: n.replace("_", "-")], ids=["as-is", "lower", "upper", "dash"]
)
def test_law_from_options_takes_every_registry_name(spelling):
    from flowseq.drag import DRAG_LAWS

    for name, cls in DRAG_LAWS.items():
        cd = 0.5 if cls is ConstantCd else None
        law = law_from_options(spelling(name), cd=cd, fluid_viscosity=1e-3, fluid_density=2.0)
        assert type(law) is cls and (law.fluid_viscosity, law.fluid_density) == (1e-3, 2.0)


def test_law_from_options_alias_and_defaults():
    assert law_from_options("constant_cd", cd=0.25) == ConstantCd(0.25)
    assert law_from_options("haider_levenspiel").sphericity == 1.0
    assert law_from_options("Haider_Levenspiel", sphericity=0.6) == HaiderLevenspiel(sphericity=0.6)
