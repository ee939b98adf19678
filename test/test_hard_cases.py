"""The hard cases of issue 26 (sph_ros/bench/hard_cases.py) at small resolution for every solver,
with the guard on: no non-finite value, no leaked particle, a speed within the scene's bound, the
particle count conserved in closed containers; and the pieces they are built from (the sloshing
frequency against the reference table, the IMU conversion, the IMU stream's delivery)."""
import math

import numpy as np
import pytest

from sph_ros.bench import hard_cases as hc
from sph_ros.bench.cases import linear_sloshing_frequency, read_reference

SOLVERS = ("muller2003", "wcsph", "dfsph", "pbf")
# small scenes: three layers of particles in each tank
SPACING = {"tank": 0.03, "sealed_tank": 0.03, "bottle": 0.01}


def short_cases():
    """The dynamic hard cases with CI durations (the bench's are longer)."""
    return {
        "flip_1g": hc.Flip(1.0, rest=0.1, flipped=0.3, after=0.2),
        "flip_3g": hc.Flip(3.0, rest=0.1, flipped=0.3, after=0.2),
        "shock": hc.Shock(rest=0.1, length=0.1, after=0.2),
        "roll": hc.Roll(rest=0.05, period=1.0, after=0.1),
        "weightless": hc.Weightless(rest=0.1, length=0.4, after=0.2),
        "slosh": hc.Slosh(periods=1.5),
        "step_x10": hc.BigStep(rest=0.1, after=0.3),
        "imu_stream": hc.ImuStream(duration=0.6),
        "long_tilt": hc.LongTilt(steps=1500, period=2.0),
    }


# closed containers for what turns the liquid over, the open tank for the rest
CELLS = [(case, "sealed_tank" if case in ("flip_1g", "flip_3g", "roll") else "tank", solver)
         for case in short_cases() for solver in SOLVERS]
# Cells that do not survive yet, each with its cause (strict: one that passes must leave the list).
KNOWN_FAILURES = {
    ("shock", "tank", "muller2003"): "the splash of the max_acceleration shock reaches the scene's "
                                     "speed_of_sound bound and the guard pauses",
}


def _cell(case, scene, solver):
    reason = KNOWN_FAILURES.get((case, scene, solver))
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(case, scene, solver, marks=marks, id=f"{case}-{scene}-{solver}")


def _speed_of_sound(scene, solver):
    from sph_ros.scene import build_scene

    return build_scene(scene, {"solver": solver, "particle_spacing": SPACING[scene]}).config[
        "speed_of_sound"]


def check_survived(result, closed):
    assert result["outcome"] in ("ok", "rolled back"), (result["outcome"], result["reason"])
    assert result["leaked"] == 0
    assert math.isfinite(result["max_speed"]) and math.isfinite(result["max_density_error"])
    figures = result["figures"]
    assert figures["closed"] == closed
    if closed:
        assert result["spilled"] == 0 and result["particles"] == figures["particles_start"]
    else:
        assert result["particles"] + result["spilled"] == figures["particles_start"]


@pytest.mark.parametrize("case,scene,solver", [_cell(*cell) for cell in CELLS])
def test_hard_case_survives(case, scene, solver):
    """Each hard case on a small scene with every solver runs to its end with the guard on: no
    non-finite value, nothing through a wall, every speed under the scene's bound, and in the
    closed tank every particle still there."""
    result = hc.run_hard_case(short_cases()[case], scene, solver, spacing=SPACING[scene])
    check_survived(result, closed=scene == "sealed_tank")
    assert result["max_speed"] <= _speed_of_sound(scene, solver)
    assert result["figures"]["sim_s"] > 0.0
    if case == "long_tilt":
        figures = result["figures"]
        assert figures["steps"] == 1500 and figures["count_end"] == figures["count_start"]
        # the energy does not grow under the slow roll: the second half's peak is no more than the
        # first half's (which holds the settling of the initial lattice) or a tenth of M g h
        assert figures["kinetic_energy_second_half_max_j"] <= max(
            figures["kinetic_energy_first_half_max_j"], 0.1 * figures["potential_energy_scale_j"])
        assert figures["rss_growth_mb"] < 50.0


@pytest.mark.parametrize("solver", SOLVERS)
def test_bottle_flip_keeps_every_particle(solver):
    """The 3 g flip in the closed bottle (a neck, a non-convex cavity): every particle stays. dfsph's
    mirrored walls shoot jets where the liquid hits the shoulder and neck, which may reach the speed
    bound (docs/stability_design.md, section 5): its run may end paused by the guard, but only on the
    speed bound, with nothing leaked or lost."""
    result = hc.run_hard_case(hc.Flip(3.0, rest=0.1, flipped=0.3, after=0.2), "bottle", solver,
                              spacing=SPACING["bottle"])
    if solver == "dfsph" and result["outcome"] == "paused":
        assert "above speed_of_sound" in result["reason"], result["reason"]
        assert result["leaked"] == 0 and result["spilled"] == 0
        assert result["particles"] == result["figures"]["particles_start"]
        return
    check_survived(result, closed=True)


@pytest.mark.parametrize("case", ["overlap", "touching_wall"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_load_cases_resolve_with_a_warning_or_refuse_with_the_reason(case, solver):
    """Overlapping regions and a region reaching into the walls either load with the warning text
    and then rest without leaking, or are refused with the SceneError's reason."""
    cases = {"overlap": hc.Overlap(duration=0.1), "touching_wall": hc.TouchingWall(duration=0.1)}
    result = hc.run_hard_case(cases[case], "tank", solver, spacing=SPACING["tank"])
    assert result["outcome"] in ("resolved", "refused"), (result["outcome"], result["reason"])
    assert result["reason"]
    if result["outcome"] == "resolved":
        assert "without a warning" not in result["reason"]
        assert result["leaked"] == 0 and math.isfinite(result["max_speed"])


def test_a_cell_that_cannot_start_is_reported_not_raised():
    """A cell whose scene is refused comes back as 'crashed' with the SceneError's text."""
    result = hc.run_hard_case("flip_1g", "tank", "dfsph", spacing=-1.0)
    assert result["outcome"] == "crashed" and "particle_spacing" in result["reason"]


def test_slosh_needs_a_box_or_a_cylinder():
    """The sloshing shake is skipped with the reason where the container has no analytic mode."""
    result = hc.run_hard_case("slosh", "l_tank", "dfsph")
    assert result["outcome"] == "skipped" and "no analytic sloshing mode" in result["reason"]


def test_sloshing_frequency_matches_the_reference_table():
    """linear_sloshing_frequency (which the shake uses) gives the reference table's first modes."""
    table = read_reference("sloshing_linear_modes.csv")
    for length, depth, mode, omega in zip(table["L_m"], table["h_m"], table["n"],
                                          table["omega_rad_s"]):
        assert linear_sloshing_frequency(length, depth, int(mode)) == pytest.approx(omega, rel=1e-5)


def test_slosh_frequency_from_the_tank_size_and_fill():
    """The shake's omega for the tank (0.4 m long, 0.1 m deep) is the linear first mode."""
    from sph_ros.scene import build_scene

    scene = build_scene("tank", {"particle_spacing": 0.02})
    case = hc.Slosh()
    case.prepare(hc.Context(scene.config, scene, 100.0))
    assert case.notes["fill_depth_m"] == pytest.approx(0.1, rel=1e-3)
    k = math.pi / 0.4
    assert case.omega == pytest.approx(math.sqrt(9.81 * k * math.tanh(k * 0.1)), rel=1e-3)


@pytest.mark.parametrize("roll", [0.0, 0.5 * math.pi, math.pi, 1.3])
def test_imu_reading_gives_gravity_in_the_container_frame(roll):
    """An IMU on a container rolled by `roll` and at rest: the node's conversion gives the world
    gravity seen from the container, R^T (0, 0, -g)."""
    force = hc.node_body_force(hc.imu_reading(roll), 100.0)
    expected = np.array([0.0, -9.81 * math.sin(roll), -9.81 * math.cos(roll)])
    assert force == pytest.approx(expected, abs=1e-9)


def test_weightless_is_an_imu_in_free_fall_through_the_node_conversion():
    """During the weightless spell the case applies what the node makes of an IMU reading zero
    specific force: no body force at all; before and after, 1 g down."""
    case = hc.Weightless(rest=0.1, length=0.2, after=0.1)
    case.prepare(hc.Context({}, None, 100.0))
    recorder = _Recorder()
    case.drive(recorder, 0.15)
    assert list(recorder.gravity) == [0.0, 0.0, 0.0]
    case.drive(recorder, 0.05)
    assert recorder.gravity == pytest.approx([0.0, 0.0, -9.81])


class _Recorder:
    def __init__(self):
        self.gravity = None


def test_imu_stream_latest_valid_message_wins_and_is_reproducible():
    """Between two steps every arrived message is parsed and the latest valid one is applied;
    rejected ones never are; the same seed gives the same stream."""
    ctx = hc.Context({}, None, 100.0)
    streams = []
    for _ in range(2):
        case = hc.ImuStream(duration=0.5)
        case.prepare(ctx)
        sim = _Recorder()
        applied = []
        for t in np.arange(0.0, 0.5, 0.004):
            before = case.next
            case.drive(sim, t)
            arrived = [msg for _, msg in case.messages[before:case.next]]
            valid = []
            for msg in arrived:
                try:
                    valid.append(hc.node_body_force(msg, 100.0))
                except hc.InputRejected:
                    pass
            if valid:
                assert np.array_equal(sim.gravity, valid[-1])
            applied.append(np.array(sim.gravity))
            assert np.all(np.isfinite(sim.gravity)) and np.linalg.norm(sim.gravity) <= 100.0
        counts = case.counts
        assert counts["delivered"] == counts["applied"] + counts["superseded"] + counts["rejected"]
        assert counts["dropped"] > 0 and counts["rejected"] > 0 and counts["superseded"] > 0
        assert counts["sent"] == 500
        streams.append(np.array(applied))
    assert np.array_equal(streams[0], streams[1])
