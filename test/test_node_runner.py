"""The solver thread without ROS, on a real (coarse) tank: inputs and commands take effect between
steps, pause stops simulated time, reset returns to the initial state, snapshots are consistent,
stop ends the thread."""
import math
import threading
import time

import numpy as np
import pytest

from conftest import wait_for
from sph_ros.nodes.runner import RunnerCallbacks, SolverRunner, warm_up
from sph_ros.simulation import Simulation, SimulationUnstable


class Recorder:
    def __init__(self):
        self.lock = threading.Lock()
        self.snapshots, self.applied, self.errors = [], [], []

    def snapshot(self, s):
        with self.lock:
            self.snapshots.append(s)

    def event(self, e):
        with self.lock:
            self.applied.append(e)

    def error(self, e):
        self.errors.append(e)

    def callbacks(self, **more):
        return RunnerCallbacks(on_snapshot=self.snapshot, on_applied=self.event,
                               on_error=self.error, **more)


@pytest.fixture
def run():
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02, "time_step": 0.001})
    initial = sim.state
    rec = Recorder()
    runner = SolverRunner(sim, real_time_factor=0.0, callbacks=rec.callbacks())
    runner.start()
    yield runner, rec, initial
    assert runner.stop(5.0)
    assert not rec.errors


def snapshot(runner, rec):
    count = len(rec.snapshots)
    runner.request_snapshot()
    wait_for(lambda: len(rec.snapshots) > count, what="a snapshot")
    return rec.snapshots[count]


def test_gravity_takes_effect_between_steps_and_is_reported(run):
    """A new gravity takes effect between two steps and is reported with its simulated time and
    step."""
    runner, rec, _ = run
    wait_for(lambda: runner.statistics()["steps"] > 5, what="steps")
    runner.set_gravity([0.0, -3.0, -9.0])
    event = wait_for(lambda: next((e for e in rec.applied if e.kind == "gravity"), None),
                     what="the gravity applied")
    np.testing.assert_array_equal(event.gravity, [0.0, -3.0, -9.0])
    later = wait_for(lambda: (s := snapshot(runner, rec)).step_count > event.step_count and s,
                     what="a later snapshot")
    np.testing.assert_array_equal(later.gravity, [0.0, -3.0, -9.0])
    assert event.time_ns > 0 and event.step_count > 5
    with pytest.raises(ValueError):
        runner.set_gravity([np.nan, 0.0, -9.81])


def test_pause_stops_time_and_reset_restores_the_initial_state(run):
    """Pausing stops simulated time, and a reset brings back the scene's initial particles at
    time 0."""
    runner, rec, initial = run
    runner.set_gravity([0.0, -3.0, -9.0])
    wait_for(lambda: runner.statistics()["steps"] > 10, what="steps")
    runner.set_paused(True)
    a = snapshot(runner, rec)
    b = snapshot(runner, rec)
    assert a.paused and (a.time_ns, a.step_count) == (b.time_ns, b.step_count)
    np.testing.assert_array_equal(a.position, b.position)
    assert a.time_ns > 0
    runner.request_reset()
    reset = wait_for(lambda: next((e for e in rec.applied if e.kind == "reset"), None),
                     what="the reset")
    assert (reset.time_ns, reset.step_count) == (0, 0)
    c = snapshot(runner, rec)
    assert (c.time_ns, c.step_count) == (0, 0)
    np.testing.assert_array_equal(c.position, initial.position)
    np.testing.assert_array_equal(c.velocity, 0.0)
    np.testing.assert_array_equal(c.gravity, [0.0, -3.0, -9.0])   # the input stays in force
    runner.set_paused(False)
    wait_for(lambda: snapshot(runner, rec).step_count > 0, what="steps after unpausing")


def test_snapshots_hold_time_and_arrays_of_the_same_step(run):
    """A snapshot's time, step count and arrays belong to the same step."""
    runner, rec, _ = run
    shots = [snapshot(runner, rec) for _ in range(3)]
    for s in shots:
        assert s.time_ns == round(s.time * 1e9)
        assert s.position.shape == (1000, 3) and s.density.shape == (1000,)
    steps = [s.step_count for s in shots]
    assert steps == sorted(steps)


def test_snapshots_are_paced_by_the_snapshot_period_and_follow_its_changes():
    """A snapshot comes after the first step at or past each due time of the snapshot period,
    follows its changes, and none comes at period 0."""
    # with the simulated time as the runner's clock, every 10.5 ms of 1 ms steps: steps 0, 11, 21,
    # 32, 42, ...; then every 4 ms
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02, "time_step": 0.001,
                                         "adaptive_time_step": False})
    rec = Recorder()
    runner = SolverRunner(sim, real_time_factor=0.0, callbacks=rec.callbacks(),
                          clock=lambda: sim.time, snapshot_period=0.0105)
    runner.start()
    try:
        wait_for(lambda: len(rec.snapshots) >= 8, what="8 paced snapshots")
        runner.set_snapshot_period(0.004)
        wait_for(lambda: rec.snapshots[-1].step_count > rec.snapshots[7].step_count + 60,
                 what="60 steps at the new period")
        runner.set_snapshot_period(0.0)
        quiet = len(rec.snapshots)
        steps = runner.statistics()["steps"]
        wait_for(lambda: runner.statistics()["steps"] > steps + 50, what="50 more steps")
        assert len(rec.snapshots) <= quiet + 1   # at most the one due when the change came
    finally:
        assert runner.stop(5.0)
    assert not rec.errors
    with rec.lock:
        counts = [s.step_count for s in rec.snapshots]
    assert counts[:8] == [math.ceil(k * 10.5 - 1e-6) for k in range(8)]
    # the change lands between two steps the solver chooses: old gaps (10, 11), maybe one shorter
    # gap at the change, then only the new period's
    gaps = np.diff(counts[8:quiet])
    fours = np.flatnonzero(gaps == 4)
    assert len(fours) >= 5 and np.all(gaps[fours[0]:] == 4) and np.all(gaps[:fours[0]] <= 11), gaps
    with pytest.raises(ValueError, match="snapshot period"):
        runner.set_snapshot_period(-1.0)


def test_statistics_report_the_state():
    """statistics() reports the simulated time, steps and the simulation's figures."""
    # the seed's model with its viscosity (without it this tank blows up)
    sim = Simulation.from_scene("tank", {"solver": "muller2003", "particle_spacing": 0.02,
                                         "time_step": 0.001, "viscosity": 0.002})
    runner = SolverRunner(sim, real_time_factor=0.0)
    runner.start()
    try:
        stats = wait_for(lambda: (s := runner.statistics())["steps_per_second"] > 0 and s,
                         what="a statistics window")
        assert stats["achieved_real_time_factor"] > 0 and stats["particles"] == 1000
        assert stats["dt"] == 0.001 and stats["error"] is None
    finally:
        assert runner.stop(5.0)
    assert not runner.running


def test_a_blown_up_run_halts_keeps_the_last_snapshot_and_a_reset_resumes_it():
    """Without the guard, a run that blows up halts: the reason goes to on_halted and to the
    statistics, the thread stays, stepping stops, due snapshots repeat the last good one, and a
    reset starts the run over."""
    # the seed's model without its viscosity blows up on this tank within a second
    sim = Simulation.from_scene("tank", {"solver": "muller2003", "particle_spacing": 0.02,
                                         "time_step": 0.001, "viscosity": 0.0})
    rec = Recorder()
    halts = []
    callbacks = rec.callbacks(on_halted=lambda reason, error: halts.append((reason, error)))
    runner = SolverRunner(sim, real_time_factor=0.0, callbacks=callbacks, snapshot_period=0.01)
    runner.start()
    try:
        wait_for(lambda: halts, what="the halt")
        [(reason, error)] = halts
        assert isinstance(error, SimulationUnstable) and "speed_of_sound" in reason
        stats = runner.statistics()
        assert stats["halted"] == reason and stats["error"] is None
        steps = stats["steps"]
        count = len(rec.snapshots)
        wait_for(lambda: len(rec.snapshots) >= count + 5, what="snapshots while halted")
        assert runner.running and runner.statistics()["steps"] == steps
        with rec.lock:
            repeated = rec.snapshots[count:]
        assert all(s is repeated[0] for s in repeated)
        assert repeated[0].step_count < steps and np.isfinite(repeated[0].velocity).all()
        runner.request_reset()
        wait_for(lambda: runner.statistics()["halted"] is None
                 and 0 < runner.statistics()["steps"] < steps, what="steps after the reset")
        assert len(halts) == 1 and not rec.errors
    finally:
        assert runner.stop(5.0)


def test_a_rebuild_replaces_a_halted_simulation_and_a_failed_one_changes_nothing():
    """request_rebuild builds a new simulation in the solver thread, which then runs from time 0
    in place of the halted one (reported, with a reset applied); a build that fails is reported
    and the current simulation goes on."""
    blowing_up = {"solver": "muller2003", "particle_spacing": 0.02, "time_step": 0.001,
                  "viscosity": 0.0}
    sim = Simulation.from_scene("tank", blowing_up)
    rec = Recorder()
    halts, rebuilt = [], []
    callbacks = rec.callbacks(on_halted=lambda reason, error: halts.append(reason),
                              on_rebuilt=lambda new, error: rebuilt.append((new, error)))
    runner = SolverRunner(sim, real_time_factor=0.0, callbacks=callbacks)
    runner.start()
    try:
        wait_for(lambda: halts, what="the halt")
        runner.request_rebuild(lambda: Simulation.from_scene(
            "tank", dict(blowing_up, viscosity=0.002, particle_spacing=0.025)))
        wait_for(lambda: rebuilt, what="the rebuild")
        [(new, error)] = rebuilt
        assert error is None and new is not sim and runner.sim is new
        assert runner.statistics()["halted"] is None
        assert any(e.kind == "reset" for e in rec.applied)
        shot = wait_for(lambda: (s := snapshot(runner, rec)).step_count > 20 and s,
                        what="steps of the new simulation")
        assert shot.position.shape == (new.particle_count, 3) != (sim.particle_count, 3)
        runner.request_rebuild(lambda: Simulation.from_scene("tank", {"particle_spacing": -1.0}))
        wait_for(lambda: len(rebuilt) == 2, what="the failed rebuild")
        assert rebuilt[1][0] is None and "particle_spacing" in str(rebuilt[1][1])
        steps = runner.statistics()["steps"]
        wait_for(lambda: runner.statistics()["steps"] > steps, what="steps after the failure")
        assert runner.sim is new and len(halts) == 1 and not rec.errors
    finally:
        assert runner.stop(5.0)


def test_a_building_runner_builds_warms_up_and_steps_in_its_own_thread():
    """SolverRunner.building builds, warms up and steps in one thread of its own, steps only
    after start(), and raises a failed build in the caller."""
    # one thread: so the OpenMP pool of every parallel loop is that thread's
    threads = {"build": set(), "step": set()}

    def factory():
        threads["build"].add(threading.get_ident())
        sim = Simulation.from_scene("tank", {"particle_spacing": 0.02, "time_step": 0.001})
        step = sim.step

        def traced_step():
            threads["step"].add(threading.get_ident())
            return step()
        sim.step = traced_step
        return sim

    runner = SolverRunner.building(factory, real_time_factor=0.0)
    assert runner.sim.step_count == 0 and runner.warm_up_s > 0.0  # warmed up, then reset
    assert len(threads["step"]) == 1  # the warm-up's step
    assert threads["build"] == threads["step"] != {threading.get_ident()}
    time.sleep(0.2)
    assert runner.statistics()["steps"] == 0
    runner.start()
    try:
        wait_for(lambda: runner.statistics()["steps"] > 3, what="steps")
    finally:
        assert runner.stop(5.0)
    assert threads["step"] == threads["build"]

    def broken():
        raise ValueError("scene key particle_spacing: must be positive")
    with pytest.raises(ValueError, match="particle_spacing"):
        SolverRunner.building(broken)
    idle = SolverRunner.building(lambda: Simulation.from_scene("tank", {"particle_spacing": 0.02}))
    assert idle.stop(5.0) and not idle.running


def test_warm_up_times_the_first_steps_and_survives_a_scene_that_fails_early():
    """The warm-up's cost estimate is the measured wall time per step and the step's simulated
    time; a scene that blows up within the measurement gives no estimate, and the run still
    starts from its initial state."""
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    estimate = warm_up(sim, 0.05)
    assert estimate.dt_s == pytest.approx(sim.scene.config["time_step_max"])
    assert 0.0 < estimate.wall_per_step_s < 10.0
    assert estimate.real_time_factor == pytest.approx(estimate.dt_s / estimate.wall_per_step_s)
    assert sim.time == 0.0 and sim.step_count == 0
    failing = Simulation.from_scene("tank", {"particle_spacing": 0.02, "speed_of_sound": 0.08})
    assert warm_up(failing, 0.5) is None
    assert failing.time == 0.0 and failing.step_count == 0
