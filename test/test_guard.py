"""The guard (core/guard.py, Simulation(guard=...)): a failed step is rolled back to the last good
state and retried smaller, the step grows back, repeated failures pause the run until reset(), and
with the guard off a blow-up still raises SimulationUnstable."""
import dataclasses
import math

import numpy as np
import pytest

from sph_ros.core.guard import CAUSES, GuardEvent, GuardSettings, scaled_parameters
from sph_ros.core.state import ParticleState
from sph_ros.simulation import Simulation, SimulationPaused, SimulationUnstable

COARSE = {"particle_spacing": 0.02}  # the tank with 1000 particles
# wcsph on the coarse tank with a fixed step ten times its stable one: it blows up in a few steps
TOO_LARGE_STEP = dict(COARSE, solver="wcsph", adaptive_time_step=False, time_step=0.01)


def test_a_non_finite_velocity_is_rolled_back_and_the_step_recovers():
    """A NaN put into a velocity makes the next step fail: it returns 0.0, time and the particles go
    back to the last kept state (finite), the event names the cause with the figures and the step
    scale is halved; after enough good steps the scale is back at 1, with one rollback counted."""
    sim = Simulation.from_scene("tank", COARSE, guard=True)
    settings = sim.guard
    for _ in range(7):
        sim.step()
    kept_time = sim.time  # not kept yet: the ring holds steps 0 and 5
    sim.raw_state.velocity[2, 10] = math.nan
    assert sim.step() == 0.0
    assert sim.time < kept_time and sim.step_count == settings.snapshot_interval
    assert np.isfinite(sim.raw_state.velocity).all()
    events = sim.take_guard_events()
    assert len(events) == 1 and isinstance(events[0], GuardEvent)
    event = events[0]
    assert event.cause == "nonfinite" and event.step == 8 and not event.paused
    assert event.scale == settings.retry_scale and "have a non-finite position" in event.detail
    assert sim.take_guard_events() == []
    d = sim.diagnostics
    assert (d["rollbacks"], d["last_rollback_cause"], d["time_step_scale"], d["paused"]) == \
        (1, "nonfinite", 0.5, False)
    assert sim.solver.parameters.time_step.maximum == pytest.approx(
        0.5 * sim.scene.config["time_step_max"])
    for _ in range(3 * settings.recovery_steps):
        sim.step()
    d = sim.diagnostics
    assert (d["rollbacks"], d["time_step_scale"]) == (1, 1.0)
    assert sim.solver.parameters.time_step.maximum == sim.scene.config["time_step_max"]


def test_rollbacks_to_the_same_kept_state_restore_the_same_particles():
    """Two failures after the same kept state (the only one, with ring_size 1) restore it twice
    alike: the kept arrays are not changed by the steps taken from them."""
    sim = Simulation.from_scene("tank", COARSE, guard=GuardSettings(ring_size=1))
    for _ in range(6):
        sim.step()
    restored = []
    for _ in range(2):
        sim.raw_state.velocity[0, 3] = math.inf
        sim.step()
        restored.append(sim.state.position)
        sim.step()
    assert [e.cause for e in sim.take_guard_events()] == ["nonfinite", "nonfinite"]
    np.testing.assert_array_equal(restored[0], restored[1])


def test_a_second_failure_from_the_same_kept_state_goes_back_one_state_further():
    """The seed of a failure may be in the newest kept state already: when the retry from it fails
    too, the guard restores the state kept before it."""
    sim = Simulation.from_scene("tank", COARSE, guard=True)
    for _ in range(12):
        sim.step()
    sim.raw_state.velocity[0, 3] = math.nan
    sim.step()
    assert sim.step_count == 10
    sim.step()
    sim.raw_state.velocity[0, 3] = math.nan
    sim.step()
    assert sim.step_count == 5 and sim.diagnostics["time_step_scale"] == 0.25


def test_a_particle_through_a_wall_is_rolled_back_as_a_leak():
    """With the guard on, a particle found through a wall fails the step (cause "leak") instead of
    being removed: nothing is counted as leaked and the count stays."""
    sim = Simulation.from_scene("tank", COARSE, guard=True)
    start = sim.particle_count
    sim.step()
    sim.raw_state.position[:, 0] = (0.225, 0.0, 0.1)  # beside the tank, below its rim
    assert sim.step() == 0.0
    event, = sim.take_guard_events()
    assert event.cause == "leak" and "through a wall" in event.detail
    d = sim.diagnostics
    assert (d["leaked_count"], d["particles"], d["last_rollback_cause"]) == (0, start, "leak")


def test_a_step_far_too_large_pauses_after_repeated_failures_until_reset():
    """A fixed step ten times the stable one fails again and again: each failure is an event with a
    cause from CAUSES; the third within the window pauses the run (SimulationPaused, which is a
    SimulationUnstable), and so does every later step, on the last good state; reset() clears the
    pause, the rollbacks and the scale."""
    settings = GuardSettings(max_failures=3, failure_window_s=10.0)
    sim = Simulation.from_scene("tank", TOO_LARGE_STEP, guard=settings)
    start = sim.particle_count
    with pytest.raises(SimulationPaused) as paused:
        for _ in range(500):
            sim.step()
    assert isinstance(paused.value, SimulationUnstable)
    events = sim.take_guard_events()
    assert len(events) == 3 and all(e.cause in CAUSES for e in events)
    assert [e.paused for e in events] == [False, False, True]
    assert sim.paused and "3 rollbacks" in sim.pause_reason
    d = sim.diagnostics
    assert d["paused"] and d["rollbacks"] == 3 and d["nonfinite_count"] == 0
    assert d["outside_count"] == 0 and d["particles"] == start
    with pytest.raises(SimulationPaused):
        sim.step()
    sim.reset()
    d = sim.diagnostics
    assert not sim.paused and sim.pause_reason == ""
    assert (d["rollbacks"], d["time_step_scale"], d["paused"], d["particles"]) == (0, 1.0, False, start)
    assert sim.solver.parameters.time_step.fixed == 0.01
    sim.step()


def test_a_scale_below_its_floor_pauses():
    """With min_scale 0.25, a failure at a scale below 0.5 would take the step below its floor: the
    run pauses at that failure, keeping its scale."""
    sim = Simulation.from_scene("tank", TOO_LARGE_STEP, guard=GuardSettings(min_scale=0.25))
    with pytest.raises(SimulationPaused, match="below 0.25"):
        for _ in range(500):
            sim.step()
    events = sim.take_guard_events()
    assert [e.scale for e in events[:2]] == [0.5, 0.25]
    assert events[-1].paused and events[-1].scale < 0.5 and sim.diagnostics["time_step_scale"] >= 0.25


def test_without_the_guard_a_blow_up_raises():
    sim = Simulation.from_scene("tank", TOO_LARGE_STEP)
    with pytest.raises(SimulationUnstable) as raised:
        for _ in range(50):
            sim.step()
    assert not isinstance(raised.value, SimulationPaused)
    assert sim.take_guard_events() == [] and sim.guard is None
    d = sim.diagnostics
    assert (d["rollbacks"], d["last_rollback_cause"], d["time_step_scale"], d["paused"]) == \
        (0, "", 1.0, False)


def test_scaled_parameters_shrink_every_step_bound_and_dfsph_tolerances():
    sim = Simulation.from_scene("tank", COARSE)
    base = sim.solver.parameters
    half = scaled_parameters(base, 0.5)
    for name in ("fixed", "minimum", "maximum", "cfl_factor", "force_factor"):
        assert getattr(half.time_step, name) == 0.5 * getattr(base.time_step, name)
    assert half.density_tolerance == 0.5 * base.density_tolerance
    assert half.divergence_tolerance == 0.5 * base.divergence_tolerance
    assert half.max_iterations == base.max_iterations and scaled_parameters(base, 1.0) is base


def test_a_state_rebuilt_from_its_arrays_owns_copies():
    sim = Simulation.from_scene("tank", COARSE)
    sim.step()
    arrays = sim.raw_state.arrays()
    assert "kappa_density" in arrays
    state = ParticleState.from_arrays(arrays, sim.grid)
    for name, value in arrays.items():
        np.testing.assert_array_equal(getattr(state, name), value)
        getattr(state, name)[...] = 0
        assert not np.shares_memory(getattr(state, name), value)


@pytest.mark.parametrize("field, value", [("ring_size", 0), ("snapshot_interval", 1.5),
                                          ("retry_scale", 1.0), ("min_scale", 0.0),
                                          ("recovery_factor", 1.0), ("max_failures", True),
                                          ("failure_window_s", math.inf)])
def test_bad_guard_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"GuardSettings.{field} must be"):
        dataclasses.replace(GuardSettings(), **{field: value})


def test_the_guard_argument_is_checked():
    scene = Simulation.from_scene("tank", COARSE).scene
    assert Simulation(scene, guard=None).guard is None
    assert Simulation(scene, guard=True).guard == GuardSettings()
    with pytest.raises(TypeError, match="guard must be"):
        Simulation(scene, guard="yes")
