"""Each solver's validation cases at a small resolution (the `bench accuracy` runs), with their
errors bounded so that a regression fails the build. The bounds sit above what these resolutions
give (pbf's within its 5% targets; printed with -s; figures: docs/solver_design.md, "Validation
tests", and docs/stability_study.md for pbf); the targets are stated where they apply."""
import math

import numpy as np
import pytest

from sph_ros.bench.cases import (fit_damped_cosine, front_error, linear_sloshing_frequency,
                                 read_reference, run_case)


def report(result):
    metrics = ", ".join(f"{k} {v:.4g}" for k, v in result["metrics"].items())
    print(f"\n{result['case']} {result['solver']} {result['particles']} particles: {metrics}; "
          f"compression avg {result['compression_avg']:.5f}; wall {result['wall_s']:.1f} s")


@pytest.fixture(scope="module")
def hydrostatic():
    return {solver: run_case("hydrostatic", solver, 10) for solver in ("wcsph", "dfsph", "pbf")}


@pytest.fixture(scope="module")
def dam_break():
    return {solver: run_case("dam_break", solver, 16) for solver in ("wcsph", "dfsph", "pbf")}


# ---- the reference data and the error measures themselves -----------------------------------------

def test_linear_sloshing_theory_matches_the_reference_table():
    """The linear sloshing frequency matches the shipped reference table and scales with the
    tank."""
    table = read_reference("sloshing_linear_modes.csv")
    for length, depth, mode, omega in zip(table["L_m"], table["h_m"], table["n"], table["omega_rad_s"]):
        assert linear_sloshing_frequency(float(length), float(depth), int(mode)) == pytest.approx(omega, rel=1e-5)
    # the sloshing scene (L = 0.2 m, h = 0.1 m) is the table's unit tank scaled by 1/5
    unit = table["omega_rad_s"][list(table["case"]).index("unit tank L=1,h=0.5")]
    assert linear_sloshing_frequency(0.2, 0.1) == pytest.approx(unit * math.sqrt(5.0), rel=1e-5)


def test_front_error_and_best_shift():
    """The dam-break front error is zero for the reference curve and finds a 0.2 time-unit
    shift."""
    front = read_reference("martin_moyce_1952_n2_1_square.csv")
    T = np.linspace(0.0, 3.5, 351)
    exact = np.interp(T, front["T"], front["Z"])
    assert front_error(T, exact, front["T"], front["Z"])[0] == pytest.approx(0.0, abs=1e-3)
    late = np.interp(T - 0.2, front["T"], front["Z"])  # the same curve 0.2 late
    error, shift = front_error(T, late, front["T"], front["Z"])
    assert front_error(T, late, front["T"], front["Z"], shift=False)[0] > 0.03
    assert error < 2e-3 and shift == pytest.approx(0.2, abs=0.01)


def test_damped_cosine_fit():
    """The damped-cosine fit recovers the frequency, damping and amplitude of a synthetic wave."""
    t = np.linspace(0.0, 2.0, 400)
    y = 0.01 + 0.005 * np.exp(-0.03 * 12.0 * t) * np.cos(12.0 * math.sqrt(1 - 0.03**2) * t + 0.3)
    fit = fit_damped_cosine(t, y, 11.0)
    assert fit["omega"] == pytest.approx(12.0, rel=1e-3)
    assert fit["damping"] == pytest.approx(0.03, abs=2e-3)
    assert fit["amplitude"] == pytest.approx(0.005 * 1.0, rel=0.05)


# ---- 1. hydrostatic tank ----------------------------------------------------------------------------

def test_wcsph_hydrostatic(hydrostatic):
    """The settled wcsph column's pressure, surface height and spurious speeds are hydrostatic
    within bounds."""
    r = hydrostatic["wcsph"]
    report(r)
    m = r["metrics"]
    assert m["bottom_pressure_error"] < 0.08
    assert m["pressure_slope_error"] < 0.06
    assert m["surface_height_error"] < 0.07  # the seed's wall rule alone: 0.35 low (muller2003)
    assert m["spurious_speed"] < 0.06
    assert r["compression_avg"] < 0.01  # the wcsph target: 1%


def test_dfsph_hydrostatic(hydrostatic):
    """The settled dfsph column's pressure profile, surface height and spurious speeds are
    hydrostatic within bounds."""
    r = hydrostatic["dfsph"]
    report(r)
    m = r["metrics"]
    # the settled column's bottom pressure moves with rounding, so the bound leaves room for it
    # (docs/solver_design.md, "Validation tests")
    assert m["bottom_pressure_error"] < 0.025
    assert m["pressure_slope_error"] < 0.06
    assert m["profile_l2_error"] < 0.10  # every particle, walls and surface included
    assert m["surface_height_error"] < 0.03
    assert m["spurious_speed"] < 0.06
    assert r["compression_avg"] < 0.0012  # its tolerance: 0.1% average


def test_pbf_hydrostatic(hydrostatic):
    """The settled pbf column's bottom pressure, pressure slope, surface height and spurious speeds
    are hydrostatic within bounds, and its density at rest is held near its tolerance."""
    r = hydrostatic["pbf"]
    report(r)
    m = r["metrics"]
    # as dfsph's, the settled column's bottom pressure moves with rounding from machine to machine
    # (docs/solver_design.md, "Validation tests")
    assert m["bottom_pressure_error"] < 0.03
    assert m["pressure_slope_error"] < 0.08
    # the layer beside a wall, pushed by its own multiplier alone, reads up to twice its
    # hydrostatic pressure (pbf.py), which the every-particle profile error holds
    assert m["profile_l2_error"] < 0.5
    assert m["surface_height_error"] < 0.06
    assert m["spurious_speed"] < 0.12
    assert r["compression_avg"] < 0.006  # its tolerance: 0.5% average
    assert r["density_error_avg"] < 0.015


# ---- 2. dam break ---------------------------------------------------------------------------------

# (front error with the best time shift, without it, residual height) per solver at a/16, with a
# margin over the runs, which lead the experiment: its floor had friction, ours is free slip
# (docs/solver_design.md, "Validation tests")
DAM_BREAK_BOUNDS = {"wcsph": (0.05, 0.15, 0.06), "dfsph": (0.035, 0.10, 0.05),
                    "pbf": (0.05, 0.16, 0.11)}


@pytest.mark.parametrize("solver", ["wcsph", "dfsph", "pbf"])
def test_dam_break_front_and_height(dam_break, solver):
    """Martin & Moyce's square column at a/16 (1024 particles) keeps each solver's front error, with
    and without the best time shift, its front position at T = 3.04 and its residual height within
    bounds (the issue's target: at most 5% for the best solver)."""
    r = dam_break[solver]
    report(r)
    m = r["metrics"]
    shifted, unshifted, height = DAM_BREAK_BOUNDS[solver]
    assert m["front_error_shifted"] < shifted
    assert m["front_error"] < unshifted
    assert -0.3 < m["front_shift"] <= 0.0  # ahead of the experiment, by less than 0.3 sqrt(a/g)
    assert m["height_error"] < height
    assert 4.56 <= m["front_Z_at_T3"] < 4.56 * 1.2  # the experiment: Z = 4.56 at T = 3.04


def test_dfsph_holds_its_tolerance_in_the_dam_break(dam_break):
    """dfsph holds its average compression tolerance through the dam break."""
    r = dam_break["dfsph"]
    assert r["compression_avg"] < 0.0012
    assert r["compression_max"] < 0.03


def test_pbf_holds_its_tolerance_in_the_dam_break(dam_break):
    """pbf, which stops iterating at a few iterations whether or not it reached its tolerance,
    still holds its average compression tolerance through the dam break."""
    r = dam_break["pbf"]
    assert r["compression_avg"] < 0.006
    assert r["compression_max"] < 0.15


# ---- 3. sloshing ----------------------------------------------------------------------------------

def test_dfsph_sloshing_frequency():
    """The 10-layer sloshing tank's first mode (dfsph) is within 6% of linear theory, damped, of the
    released tilt's amplitude, with no particle out of the tank and no fallback of the mirrored-wall
    solve."""
    r = run_case("sloshing", "dfsph", 10)
    report(r)
    m = r["metrics"]
    assert m["frequency_error"] < 0.06
    assert m["escaped"] == 0
    assert m["wall_fallbacks"] == 0
    assert 0.0 < m["damping_ratio"] < 0.2
    assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.3)
    assert m["fit_residual"] < 0.1


def test_pbf_sloshing_frequency():
    """The 10-layer sloshing tank's first mode (pbf), over four tilts that differ by rounding, is
    within 5% of linear theory on average (the issue's target), damped, of the released tilt's
    amplitude, with no particle out of the tank."""
    # a single coarse run's frequency is sensitive to rounding, so the target bounds the mean
    # (docs/stability_study.md, "pbf in the report and the hard cases")
    frequency_errors = []
    for k in range(4):
        r = run_case("sloshing", "pbf", 10, tilt_deg=4.0 * (1.0 + k * 1e-5))
        report(r)
        m = r["metrics"]
        assert m["frequency_error"] < 0.07
        assert m["escaped"] == 0
        assert 0.0 < m["damping_ratio"] < 0.2
        assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.3)
        assert m["fit_residual"] < 0.1
        assert r["compression_avg"] < 0.006  # its tolerance: 0.5% average
        frequency_errors.append(m["frequency_error"])
    assert np.mean(frequency_errors) < 0.05


def test_dfsph_sloshing_stays_in_the_tank_at_a_tight_tolerance():
    """At density_tolerance 2e-4 and at most 20 iterations the mirrored-wall solve falls back to
    Akinci's wall factor on a step or few, and the ramp back over RAMP_STEPS keeps every particle in
    the tank and the wave intact, over six tilts that differ by rounding."""
    frequency_errors = []
    for k in range(6):
        r = run_case("sloshing", "dfsph", 10, {"dfsph.density_tolerance": 2e-4,
                                                "dfsph.max_iterations": 20},
                     tilt_deg=4.0 * (1.0 + k * 1e-5))
        report(r)
        m = r["metrics"]
        assert 1 <= m["wall_fallbacks"] <= 3  # the case exercises the fallback, and the ramp holds it
        assert m["escaped"] == 0
        assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.3)
        assert m["fit_residual"] < 0.1
        frequency_errors.append(m["frequency_error"])
    assert np.mean(frequency_errors) < 0.06


def test_dfsph_relaxes_its_jacobi_update_for_a_wide_support():
    """At a support of 2.5 spacings the plain Jacobi update (omega = 1) lets the 10-layer tank's
    fluid spread, and the default relaxation keeps it near rest density with its wave intact."""
    wide = {"effective_radius": 2.5 * 0.01}
    plain = run_case("sloshing", "dfsph", 10, {**wide, "dfsph.relaxation": 1.0})
    relaxed = run_case("sloshing", "dfsph", 10, wide)
    report(plain)
    report(relaxed)
    assert plain["density_error_avg"] > 0.012
    assert relaxed["density_error_avg"] < 0.008
    m = relaxed["metrics"]
    assert m["escaped"] == 0 and m["wall_fallbacks"] == 0
    # the 800-particle wave's frequency and amplitude move with rounding (docs/solver_design.md,
    # "Validation tests")
    assert m["frequency_error"] < 0.06
    assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.15)


def test_dfsph_sloshing_with_wendland_over_three_spacings_converges_from_below():
    """With Wendland C2 over a support of 3 spacings the sloshing wave is slow by a smoothing error
    that shrinks from 10 to 20 layers, with no particle out of the tank and no fallback."""
    wide = {"kernel": "wendland_c2"}
    coarse = run_case("sloshing", "dfsph", 10, {**wide, "effective_radius": 3 * 0.01})
    fine = run_case("sloshing", "dfsph", 20, {**wide, "effective_radius": 3 * 0.005})
    report(coarse)
    report(fine)
    slow_coarse = coarse["metrics"]["frequency_error_signed"]
    slow_fine = fine["metrics"]["frequency_error_signed"]
    assert -0.15 < slow_coarse < -0.045
    assert -0.04 < slow_fine < 0.0
    assert abs(slow_fine) < 0.6 * abs(slow_coarse)  # h^2 would give a quarter
    assert fine["density_error_avg"] < 0.02
    m = fine["metrics"]
    assert m["escaped"] == 0 and m["wall_fallbacks"] == 0
    assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.15)
    assert m["fit_residual"] < 0.05


def test_dfsph_does_not_take_a_slow_solve_for_a_diverging_one():
    """At 20 layers and density_tolerance 5e-4 the clamped Jacobi's passing rise in error is not
    taken for a divergence (dfsph.GROWING): the solve never falls back and no particle leaves the
    tank."""
    r = run_case("sloshing", "dfsph", 20, {"dfsph.density_tolerance": 5e-4})
    report(r)
    m = r["metrics"]
    assert m["wall_fallbacks"] == 0
    assert m["escaped"] == 0
    assert m["frequency_error"] < 0.06
