"""Each solver's validation cases at a small resolution (the `bench accuracy` runs), with their
errors bounded so that a regression fails the build. The bounds sit about 1.5-2x above the values
measured at these resolutions (printed with -s); the issue's targets are stated where they apply.

Runtime on 2 shared cores: about 1-2 minutes plus the first compilation of the solvers."""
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
    return {solver: run_case("hydrostatic", solver, 10) for solver in ("wcsph", "dfsph")}


@pytest.fixture(scope="module")
def dam_break():
    return {solver: run_case("dam_break", solver, 16) for solver in ("wcsph", "dfsph")}


# ---- the reference data and the error measures themselves -----------------------------------------

def test_linear_sloshing_theory_matches_the_reference_table():
    table = read_reference("sloshing_linear_modes.csv")
    for length, depth, mode, omega in zip(table["L_m"], table["h_m"], table["n"], table["omega_rad_s"]):
        assert linear_sloshing_frequency(float(length), float(depth), int(mode)) == pytest.approx(omega, rel=1e-5)
    # the sloshing scene (L = 0.2 m, h = 0.1 m) is the table's unit tank scaled by 1/5
    unit = table["omega_rad_s"][list(table["case"]).index("unit tank L=1,h=0.5")]
    assert linear_sloshing_frequency(0.2, 0.1) == pytest.approx(unit * math.sqrt(5.0), rel=1e-5)


def test_front_error_and_best_shift():
    front = read_reference("martin_moyce_1952_n2_1_square.csv")
    T = np.linspace(0.0, 3.5, 351)
    exact = np.interp(T, front["T"], front["Z"])
    assert front_error(T, exact, front["T"], front["Z"])[0] == pytest.approx(0.0, abs=1e-3)
    late = np.interp(T - 0.2, front["T"], front["Z"])  # the same curve 0.2 late
    error, shift = front_error(T, late, front["T"], front["Z"])
    assert front_error(T, late, front["T"], front["Z"], shift=False)[0] > 0.03
    assert error < 2e-3 and shift == pytest.approx(0.2, abs=0.01)


def test_damped_cosine_fit():
    t = np.linspace(0.0, 2.0, 400)
    y = 0.01 + 0.005 * np.exp(-0.03 * 12.0 * t) * np.cos(12.0 * math.sqrt(1 - 0.03**2) * t + 0.3)
    fit = fit_damped_cosine(t, y, 11.0)
    assert fit["omega"] == pytest.approx(12.0, rel=1e-3)
    assert fit["damping"] == pytest.approx(0.03, abs=2e-3)
    assert fit["amplitude"] == pytest.approx(0.005 * 1.0, rel=0.05)


# ---- 1. hydrostatic tank ----------------------------------------------------------------------------

def test_wcsph_hydrostatic(hydrostatic):
    r = hydrostatic["wcsph"]
    report(r)
    m = r["metrics"]
    assert m["bottom_pressure_error"] < 0.08  # measured 0.052 at 10 layers, 0.015 at 20
    assert m["pressure_slope_error"] < 0.06
    assert m["surface_height_error"] < 0.07  # the seed's wall rule alone: 0.35 low (muller2003)
    assert m["spurious_speed"] < 0.06
    assert r["compression_avg"] < 0.01  # the wcsph target: 1%


def test_dfsph_hydrostatic(hydrostatic):
    r = hydrostatic["dfsph"]
    report(r)
    m = r["metrics"]
    # measured 0.0075, 0.0100, 0.0152 and 0.0166 at 0.8 s from round-off-level differences
    # (summation order; 1e-12 m start perturbations: 0.0005-0.024), and 0.02-0.04 in runs of 1.2-2 s:
    # the settled dfsph column's bottom pressure drifts (open, issue 5)
    assert m["bottom_pressure_error"] < 0.025
    assert m["pressure_slope_error"] < 0.06  # measured 0.038
    assert m["profile_l2_error"] < 0.10  # every particle, walls and surface included
    assert m["surface_height_error"] < 0.03
    assert m["spurious_speed"] < 0.06
    assert r["compression_avg"] < 0.0012  # its tolerance: 0.1% average


# ---- 2. dam break ---------------------------------------------------------------------------------

# measured at a/16 (water's viscosity, free-slip walls): front error with the best time shift
# wcsph 0.035, dfsph 0.020; without it 0.10 and 0.067 (the simulations run ahead of the experiment,
# whose floor friction they lack); residual height 0.036, 0.024
DAM_BREAK_BOUNDS = {"wcsph": (0.05, 0.15, 0.06), "dfsph": (0.035, 0.10, 0.05)}


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_dam_break_front_and_height(dam_break, solver):
    """Martin & Moyce's square column at a/16 (1024 particles). The issue's target: at most 5% for
    the best solver (with the best time shift here; PySPH's 2D WCSPH: 11.7%)."""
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
    r = dam_break["dfsph"]
    assert r["compression_avg"] < 0.0012
    assert r["compression_max"] < 0.03


# ---- 3. sloshing ----------------------------------------------------------------------------------

def test_dfsph_sloshing_frequency():
    """Tank L = 0.2 m, still depth 0.1 m, only 10 layers (800 particles): the observed (damped)
    first-mode frequency measured 2.0-2.6% above linear theory (round-off-level differences; the
    default kernel misses the 2% target at every resolution, docs/sloshing_study.md section 10),
    damping ratio 0.10; the released amplitude is the tilt's projection on the mode (8/pi^2 L/2
    tan 4 deg). No particle leaves the tank and the mirrored-wall solve never falls back."""
    r = run_case("sloshing", "dfsph", 10)
    report(r)
    m = r["metrics"]
    assert m["frequency_error"] < 0.06
    assert m["escaped"] == 0
    assert m["wall_fallbacks"] == 0
    assert 0.0 < m["damping_ratio"] < 0.2
    assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.3)
    assert m["fit_residual"] < 0.1


def test_dfsph_sloshing_stays_in_the_tank_at_a_tight_tolerance():
    """The same tank at density_tolerance 2e-4 with at most 20 iterations: the mirrored-wall solve
    does not converge in time on some step and falls back to Akinci's wall factor. Switching the
    factor back to 2 at once kicks the fluid that had settled against the softer walls into further
    fallbacks (measured with the Chebyshev solve, RAMP_STEPS 1: 17 fallbacks, fit residual
    0.11-0.14; before it, at 50 iterations: 16 fallbacks and the wave 8.6% fast, and at 100, before
    the vectorised kernels, 36 of 800 particles out of the tank); the ramp over RAMP_STEPS keeps
    every particle in and the wave intact. 50 iterations no longer forced a fallback once the solve
    was accelerated.

    When the fallback comes, and so the wave's frequency, moves with rounding: over ten tilts of
    4 x (1 + k 1e-5) degrees the frequency error measured 1.6-6.3% (mean 4.3%; 1-2 fallbacks each),
    and dfsph's float32 density and viscous passes, equal to the float64 ones within 1e-6, moved
    the 4-degree run from 4.3% to 6.2% (over the ten tilts: mean 4.5%, 3.4-5.9%). So the frequency
    is bounded on the mean of six such tilts (the spread over ten, 1.3%, leaves the mean of six about
    0.5% wide), each run on the fallbacks, escapes, fit and amplitude."""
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
    """The 10-layer tank with a support of 2.5 spacings, where D^-1 A's largest eigenvalue on the
    rest lattice is 4.38 against 2.82 at the default 2 spacings: with the plain update (omega = 1)
    an overshooting solve leaves under-density that the clamped solve never takes back, so the
    fluid spreads (measured: 2.0% average density error, the wave 13% too high); the default
    relaxation (omega = 2.82 / 4.38 = 0.64) keeps it water (0.56%, as at 2 spacings: 0.47%)."""
    wide = {"effective_radius": 2.5 * 0.01}
    plain = run_case("sloshing", "dfsph", 10, {**wide, "dfsph.relaxation": 1.0})
    relaxed = run_case("sloshing", "dfsph", 10, wide)
    report(plain)
    report(relaxed)
    assert plain["density_error_avg"] > 0.012
    assert relaxed["density_error_avg"] < 0.008
    m = relaxed["metrics"]
    assert m["escaped"] == 0 and m["wall_fallbacks"] == 0
    # the 800-particle wave's frequency moves with rounding: 1.9% before the pair loops were
    # rewritten to vectorise, 0.7% after with Numba's kernels loaded from its cache, 4.5% with them
    # compiled in the process
    assert m["frequency_error"] < 0.06
    # rel 0.15: the amplitude moves with rounding: -6.5% with Numba's kernels compiled in the
    # process, +2.5% with them loaded from its cache; with float32 pair gradients -10.4% and +4.4%
    # (the plain wide update: -33%)
    assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.15)


def test_dfsph_sloshing_with_wendland_over_three_spacings_converges_from_below():
    """Wendland C2 over a support of 3 spacings (the report's sloshing variant; docs/sloshing_study.md
    section 10): the smoothing error of the wide kernel makes the wave slow, and falls as h^2, while
    the neighbour-count offset of the default 2 spacings (a plateau of about +5.5% from 20 layers on)
    is gone. Measured: -10.1% at 10 layers, -2.5% at 20 (-2.75% at 8 degrees), -1.9% at 30 (the
    2% target; too slow for CI). The 10-layer wave (800 particles, damping ratio 0.07-0.09) moves
    with rounding: -8.2% and -5.9% (20 layers: -2.5%, -3.0%) before and after the viscous pass
    began reading the stored pair gradients (the same accelerations to rounding), hence its wide
    bounds. No particle leaves the tank, the solve never falls back. Without the relaxed Jacobi
    update (dfsph.relaxation 1) the fluid spreads (measured: average density error 14% / 20%) and
    the wave reads +1.7% / +2.1%, which these bounds reject."""
    wide = {"kernel": "wendland_c2"}
    coarse = run_case("sloshing", "dfsph", 10, {**wide, "effective_radius": 3 * 0.01})
    fine = run_case("sloshing", "dfsph", 20, {**wide, "effective_radius": 3 * 0.005})
    report(coarse)
    report(fine)
    slow_coarse = coarse["metrics"]["frequency_error_signed"]
    slow_fine = fine["metrics"]["frequency_error_signed"]
    assert -0.15 < slow_coarse < -0.045
    assert -0.04 < slow_fine < 0.0
    assert abs(slow_fine) < 0.6 * abs(slow_coarse)  # h^2 would give a quarter; measured 0.30, 0.51
    assert fine["density_error_avg"] < 0.02  # measured 1.1% (mostly under-density)
    m = fine["metrics"]
    assert m["escaped"] == 0 and m["wall_fallbacks"] == 0
    assert m["amplitude"] == pytest.approx(m["expected_amplitude"], rel=0.15)
    assert m["fit_residual"] < 0.05


def test_dfsph_does_not_take_a_slow_solve_for_a_diverging_one():
    """20 layers (6400 particles) at density_tolerance 5e-4: the clamped Jacobi's error can rise for
    several iterations before it falls. With GROWING = 8 that was taken for a divergence (measured:
    4 fallbacks to the softer walls, then 40 particles out of the tank; 1 fallback with the ramp);
    with 40 the solve carries on and never falls back."""
    r = run_case("sloshing", "dfsph", 20, {"dfsph.density_tolerance": 5e-4})
    report(r)
    m = r["metrics"]
    assert m["wall_fallbacks"] == 0
    assert m["escaped"] == 0
    assert m["frequency_error"] < 0.06
