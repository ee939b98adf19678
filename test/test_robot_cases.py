"""The robot-in-the-loop validation cases (bench/robot_cases.py) at their `bench accuracy`
resolutions, dfsph, with bounds that a regression of the load ledger, the frame terms, the pose
tracker or the solver breaks. Figures, finer resolutions and the commands that give them:
docs/robot_loop_validation.md."""
import math

import numpy as np
import pytest

from sph_ros.bench import cli
from sph_ros.bench.cases import CASES, G, linear_sloshing_frequency, run_case
from sph_ros.bench.robot_cases import (LOAD_DEPTH, LOAD_LENGTH, SURGE_REFERENCE, fit_forced_impulse,
                                       ring_profile, paraboloid_misfit, read_reference,
                                       surface_points, sway_force_factor, tilted_liquid_centre)


def report(result):
    metrics = ", ".join(f"{k} {v:.4g}" for k, v in result["metrics"].items())
    print(f"\n{result['case']} {result['solver']} {result['particles']} particles: {metrics}; "
          f"wall {result['wall_s']:.1f} s")


# ---- the analytic references and the measures themselves -------------------------------------------

def test_tilted_liquid_centre_is_the_wedge_of_a_tilted_surface():
    """The centre of a tilted liquid matches a direct integration of the column z_s(x) = h + x
    tan(tilt) over the tank, and its shift is a sizeable part of the torque (so the case's bound
    tests it)."""
    length, depth, tilt = 0.2, 0.1, math.radians(10.0)
    x = np.linspace(-0.5 * length, 0.5 * length, 200001)
    column = depth + x * math.tan(tilt)
    xc, zc = tilted_liquid_centre(length, depth, tilt)
    assert xc == pytest.approx(np.trapezoid(x * column, x) / np.trapezoid(column, x), rel=1e-6)
    assert zc == pytest.approx(np.trapezoid(0.5 * column ** 2, x) / np.trapezoid(column, x), rel=1e-6)
    upright = 0.5 * depth * math.sin(tilt)  # the torque's lever if the liquid did not shift
    assert (xc * math.cos(tilt) + zc * math.sin(tilt)) / upright - 1.0 > 0.3


def test_sway_force_factor_limits_and_resonance():
    """The linear sway force is the rigid mass at low frequency, grows towards the first mode and
    changes sign across it, and its sum of odd modes converges."""
    length, depth = 0.2, 0.1
    omega1 = linear_sloshing_frequency(length, depth)
    assert sway_force_factor(length, depth, 1e-3 * omega1) == pytest.approx(1.0, abs=1e-5)
    assert sway_force_factor(length, depth, 0.8 * omega1) == pytest.approx(1.847, abs=2e-3)
    assert sway_force_factor(length, depth, 0.99 * omega1) > 20.0
    assert sway_force_factor(length, depth, 1.01 * omega1) < -20.0
    assert sway_force_factor(length, depth, 0.8 * omega1, modes=200) == pytest.approx(
        sway_force_factor(length, depth, 0.8 * omega1), rel=1e-6)


def test_forced_impulse_fit_recovers_amplitude_phase_and_the_free_mode():
    """The impulse fit recovers a forced force's sin and cos parts next to a decaying free mode."""
    omega, free = 9.5, 12.1
    t = np.linspace(0.5, 5.0, 3000)
    force_sin, force_cos = 0.27, -0.03
    impulse = (-force_sin / omega * np.cos(omega * t) + force_cos / omega * np.sin(omega * t)
               + 0.01 * np.exp(-0.05 * free * (t - t[0])) * np.cos(free * math.sqrt(1 - 0.05 ** 2) * t + 1.0)
               + 0.002 + 1e-4 * t)
    fit = fit_forced_impulse(t, impulse, omega, 11.9)
    assert fit["f_sin"] == pytest.approx(force_sin, rel=1e-3)
    assert fit["f_cos"] == pytest.approx(force_cos, abs=3e-4)
    assert fit["free_omega"] == pytest.approx(free, rel=0.01) and fit["residual"] < 0.01


def test_paraboloid_measure_reads_a_sampled_paraboloid_exactly():
    """Top particles of a lattice under a paraboloid give the paraboloid back (level aside), and
    a flat one reads a zero rise."""
    rng = np.random.default_rng(1)
    radius, curvature, s = 0.04, 15.6, 0.004
    points = rng.uniform(-radius, radius, (2, 20000))
    points = points[:, np.hypot(*points) < radius]
    r = np.hypot(*points)
    z = 0.06 + curvature * r * r - 0.5 * s * rng.uniform(0, 1, r.size)  # below the surface
    edges = np.linspace(0.0, radius, 11)
    top_r, top_z = surface_points(np.vstack([points, z]), 2 * s)
    profile, mean_r2 = ring_profile(top_r, top_z, edges)
    error, _, fit = paraboloid_misfit(profile, mean_r2, edges, curvature)
    assert error < 0.02 * curvature * radius ** 2 and fit == pytest.approx(curvature, rel=0.03)
    flat, _, _ = paraboloid_misfit(profile, mean_r2, edges, 0.0)
    assert flat > 0.25 * curvature * radius ** 2  # the flat model misses a paraboloid


def test_the_cases_are_registered_in_bench():
    """The four cases are in run_case's table and `bench accuracy`'s choices."""
    for case in ("settled_load", "spun_cylinder", "swayed_tank", "faltinsen_surge"):
        assert case in CASES and case in cli.ACCURACY_RESOLUTIONS
    table = read_reference(SURGE_REFERENCE)
    assert len(table["t_s"]) == 171 and table["eta_m"].max() == pytest.approx(0.1421)


# ---- 1. the settled tank's wrench ----------------------------------------------------------------

def test_settled_tilted_tank_wrench_is_its_weight_and_the_tilted_centres_moment():
    """A tank settled under gravity tilted 10 degrees (800 particles) presses on its container with
    its weight along gravity within 1% and the moment M c x g_b of the analytic tilted liquid's
    centre within 2% (the liquid's shift to the low wall is 40% of that moment)."""
    r = run_case("settled_load", "dfsph", 10)
    report(r)
    m = r["metrics"]
    assert m["vertical_force_error"] < 0.01 and m["force_error"] < 0.01
    assert m["torque_error"] < 0.02
    assert m["balance_error"] < 0.005  # the ledger's torque is the particles' own centre's
    assert m["centre_shift_error"] < 0.05 and m["escaped"] == 0


# ---- 2. the spun cylinder ------------------------------------------------------------------------

def test_spun_cup_surface_is_the_paraboloid_and_flat_without_the_frame_terms():
    """The cup spun to w0 (a 25 mm rise, about 5000 particles) holds solid-body rotation and its
    surface follows z0 + w0^2 r^2 / (2 g): within 5% of the rise (RMS) away from the wall's kernel
    support and over the whole radius, the fitted rise within 15%; with rotating_frame false the
    same schedule leaves it flat within 3% of that rise."""
    r = run_case("spun_cylinder", "dfsph", 10)
    report(r)
    m = r["metrics"]
    assert m["interior_rms_error"] < 0.05
    assert m["surface_rms_error"] < 0.05
    assert abs(m["rise_fit_error"]) < 0.15
    assert m["relative_speed_rms"] < 0.03  # solid-body rotation: the liquid at rest in the cup
    assert m["frame_off_rms"] < 0.03 and abs(m["frame_off_rise_fit"]) < 0.1 * m["rise"]
    assert m["escaped"] == 0


# ---- 3. the swayed tank ----------------------------------------------------------------------------

def test_swayed_tank_force_matches_linear_sloshing_theory():
    """The tank swayed at 0.8 of its first mode (800 particles) pushes on its container with the
    force of linear theory (rigid mass plus the odd modes: 1.85 times the rigid mass's) within 5% in
    amplitude and 10 degrees in phase (theory: in phase; the lag is the scheme's damping)."""
    r = run_case("swayed_tank", "dfsph", 10)
    report(r)
    m = r["metrics"]
    assert abs(m["amplitude_error"]) < 0.05
    assert abs(m["phase_error_deg"]) < 10.0
    assert m["fit_residual"] < 0.2
    assert abs(m["mean_force"]) < 0.05 * m["force_exact"] and m["escaped"] == 0


# ---- 4. Faltinsen et al. (2000) ------------------------------------------------------------------

def test_faltinsen_surge_wave_by_the_wall_through_the_pose_tracker():
    """The surged tank driven by 100 Hz poses through motion.PoseTracker (2580 particles): the
    elevation 0.05 m from the left wall follows the experiment's over the whole record (9.9 s) within
    10% of its wave height (RMS)."""
    r = run_case("faltinsen_surge", "dfsph", 15)
    report(r)
    m = r["metrics"]
    assert m["pose_driven"] == 1.0
    assert m["elevation_rms_error"] < 0.10
    assert m["escaped"] == 0
