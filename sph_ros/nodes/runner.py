"""The solver thread of sim_node: steps a `Simulation`, paces it against the wall clock, applies inputs
between steps and hands out snapshots. No ROS in here: the node talks to it through thread-safe calls.

Why a thread of its own (and not a timer callback in the executor):
- A step is one call into numba kernels compiled `nogil`, milliseconds long. Run from a
  timer callback it would hold the executor for that long and delay subscriptions, services and
  publishing; run here, the kernels release the GIL and the executor keeps serving callbacks while the
  step computes.
- Only this thread touches the `Simulation`. Everything the executor asks for (new gravity, reset,
  pause, target real-time factor, a snapshot) is posted under a short lock (a few field assignments,
  never held across a step) and taken up *between* steps, so an input is never applied mid-step and
  the executor never waits for a step.
- Snapshots (copies of the state arrays with their simulated time) are taken between steps, every
  `snapshot_period` wall seconds and on request, and passed to `on_snapshot` from this thread (which
  sim_node packs and publishes there, see `sph_ros.nodes.sim_node`). A snapshot's time, step count
  and arrays therefore always belong together, as do the liquid's load on the container, its mass
  and centre of mass and the probe values it carries, and the mean wrench between it and the
  previous snapshot (consecutive loads, never across a reset or rebuild).

One thread owns the simulation from its build on (`SolverRunner.building`): numba's parallel loops
run on libgomp, which gives every thread that starts one a pool of its own, and once the pools'
threads outnumber the cores it cuts their spin-wait before sleeping (libgomp's throttled
GOMP_SPINCOUNT), so every loop of a step then pays a wake-up (figures: docs/node_design.md, "One
thread builds and steps the simulation").

A blow-up does not end the thread. With the simulation's guard on, a failed step is rolled back
inside `Simulation.step()`; the runner drains `take_guard_events()` after every step, keeps a tally
(rollbacks since the last reset, the last cause) and hands each event to `on_guard_event`. When the
step raises instead (`SimulationPaused` after repeated failures, `SimulationUnstable` with the guard
off, or any other error of the step) the runner *halts*: it stops stepping, reports the reason
(`statistics()["halted"]`, `on_halted`), keeps serving requests, and answers every due snapshot
with the last one it handed out, the last good state. A reset or a rebuild ends the halt.

A rebuild (`request_rebuild(factory)`, sim_node's run-time scene overrides) builds and warms up a
new simulation in this thread between two steps and runs it from its time 0 in place of the current
one, as a reset would; a build that fails leaves the current one running.

Snapshot times never go backwards between resets: after a rollback the simulated time falls back
a little, and a snapshot that comes due then waits until the simulated time is back at or past the
last one handed out, so that published stamps, `/clock` and a recording's frames stay monotonic.

Pacing: simulated time follows `anchor_sim + factor * (wall - anchor_wall)`. When the solver is ahead
it sleeps (waking at once for requests and stop); when it falls behind by more than `MAX_LAG_S` of
wall time it re-anchors, i.e. runs flat out without trying to catch up on the lost time, and the
achieved factor (simulated / wall seconds over the last window) is reported. A factor of 0 means as
fast as possible. Pausing and unpausing re-anchor too.
"""
import threading
import time
from dataclasses import dataclass

import numba
import numpy as np

from ..core.frame import STILL, FrameMotion, mean_wrench
from ..io.messages import seconds_to_ns
from ..simulation import SimulationUnstable

MAX_LAG_S = 0.25          # wall seconds behind the target before the debt is dropped
MAX_SLEEP_S = 0.05        # longest single wait while ahead or paused (requests wake it earlier)
STATS_WINDOW_S = 1.0      # window of the achieved real-time factor and steps per second
COST_PROBE_S = 0.3        # wall seconds of steps timed at start for the expected cost (a short wait)
# The warm-up's one turning step: slow enough to change nothing that the reset after it keeps, and
# turning, so that the frame kernel is compiled (or loaded from the cache) before the run's first
# turning step.
WARM_UP_TURNING = FrameMotion(angular_velocity=(0.0, 0.0, 1e-3),
                              angular_acceleration=(0.0, 0.0, 1e-3))


@dataclass(frozen=True)
class CostEstimate:
    """What a step of the scene costs on this machine, measured over its first steps from the
    initial state: wall seconds per step, the simulated seconds of a step, and their ratio, the
    real-time factor to expect."""

    wall_per_step_s: float
    dt_s: float

    @property
    def real_time_factor(self):
        return self.dt_s / self.wall_per_step_s if self.wall_per_step_s > 0.0 else float("inf")


SOLVER_NAMES = {"muller2003": "the seed's model, Müller et al. 2003",
                "wcsph": "weakly compressible SPH, Becker & Teschner 2007",
                "dfsph": "divergence-free SPH, Bender & Koschier 2017",
                "pbf": "position-based fluids, Macklin & Müller 2013"}


def solver_summary(sim, estimate):
    """One line for the log at start: the solver, its step and tolerance, and what a step costs
    here (`CostEstimate`, or None)."""
    config = sim.scene.config
    name = config["solver"]
    if config["adaptive_time_step"]:
        step = f"adaptive steps up to {config['time_step_max'] * 1e3:g} ms"
    else:
        step = f"fixed {config['time_step'] * 1e3:g} ms steps"
    tolerance = ""
    if name in ("dfsph", "pbf"):
        tolerance = f", density tolerance {config[name]['density_tolerance'] * 100:g}%"
    text = f"solver {name} ({SOLVER_NAMES.get(name, name)}): {step}{tolerance}"
    if estimate is not None:
        text += (f"; expected cost, from its first steps on this machine: "
                 f"{estimate.wall_per_step_s * 1e3:.1f} ms per {estimate.dt_s * 1e3:.2f} ms step, a "
                 f"real-time factor of about {estimate.real_time_factor:.2f} on "
                 f"{numba.get_num_threads()} Numba threads")
    return text


def warm_up(sim, measure_s=0.0):
    """What sim_node does to a fresh simulation before going live: one step, the diagnostics and the
    state (compiling every kernel), one step of a turning frame (the frame kernel), then, for
    `measure_s` > 0, steps for about that many wall seconds to time them, then a reset.
    `replay --resimulate` starts the same way. Returns the `CostEstimate` (None without a
    measurement)."""
    sim.step()
    sim.frame_motion = WARM_UP_TURNING
    sim.step()
    sim.frame_motion = STILL
    sim.diagnostics
    sim.state
    estimate = None
    if measure_s > 0.0:
        steps, wall, simulated = 0, 0.0, 0.0
        try:
            while wall < measure_s or steps < 3:
                started = time.perf_counter()
                dt = sim.step()
                wall += time.perf_counter() - started
                simulated += dt
                steps += 1
            estimate = CostEstimate(wall / steps, simulated / steps)
        except SimulationUnstable:  # a scene that fails this early is the run's to report, live
            estimate = None
    sim.reset()
    return estimate


@dataclass
class Applied:
    """An input or command that took effect between two steps: `kind` 'gravity' (a body force and
    frame motion, `set_gravity` or `set_motion`) or 'reset', at simulated time `time_ns` (after the
    reset, for a reset) before step `step_count` + 1; `gravity` the body force at the container
    origin and `frame_motion` the container's turning in force from then on."""

    kind: str
    time_ns: int
    step_count: int
    gravity: np.ndarray
    frame_motion: FrameMotion = STILL


@dataclass
class Snapshot:
    """The state between two steps, with its simulated time (float s and exact integer ns)."""

    time: float
    time_ns: int
    step_count: int
    position: np.ndarray
    velocity: np.ndarray
    density: np.ndarray
    pressure: np.ndarray
    gravity: np.ndarray
    paused: bool
    particle_id: np.ndarray    # (N,) each row's index in the scene's initial particles
    load: object = None        # `core.frame.ContainerLoad`: the liquid's push since time 0
    liquid: object = None      # `Simulation.liquid_state()`: mass, centre of mass, spilled, fill
    wrench: object = None      # `MeanWrench` since the previous snapshot, or None
    probes: object = None      # {probe name: value}; None for a scene without probes


@dataclass(frozen=True)
class MeanWrench:
    """The mean wrench the liquid exerted on the container over simulated [`start`, `end`] s:
    `force` (3,) N and `torque` (3,) N m about the container origin, container frame
    (`core.frame.mean_wrench` of the two snapshots' loads)."""

    start: float
    end: float
    force: np.ndarray
    torque: np.ndarray


@dataclass
class RunnerCallbacks:
    """What the solver thread calls (each may be None):
    `on_snapshot(Snapshot)`; `on_applied(Applied)` (for recorders: the exact simulated time and
    step at which each input took effect); `on_guard_event(GuardEvent)` (each rollback or pause of
    the guard, after the step that made it); `on_halted(reason, exception)` (the step raised, or
    the guard paused the run (exception None): the runner stops stepping until a reset);
    `on_rebuilt(sim, exception)` (a requested rebuild: the new simulation, which runs from then
    on, or None and what the build raised); `on_error(exception)` (the thread itself failed and
    ends)."""

    on_snapshot: object = None
    on_applied: object = None
    on_guard_event: object = None
    on_halted: object = None
    on_rebuilt: object = None
    on_error: object = None


@dataclass
class GuardTally:
    """What the guard did since the last reset: `rollbacks`, the latest event (`last`, a
    `sph_ros.core.guard.GuardEvent`, or None) and the wall-clock time it was taken (`last_wall`,
    the runner's clock)."""

    rollbacks: int = 0
    last: object = None
    last_wall: float = float("nan")

    def figures(self):
        last = self.last
        return {"rollbacks": self.rollbacks,
                "last_rollback_cause": "" if last is None else last.cause,
                "last_rollback_detail": "" if last is None else last.detail,
                "last_rollback_time": float("nan") if last is None else float(last.time),
                "last_rollback_wall": self.last_wall}


class SolverRunner:
    """Runs `sim` in a thread: `start()`, `stop()`, `set_gravity()`, `set_motion()`, `request_reset()`,
    `set_paused()`, `set_real_time_factor()`, `set_snapshot_period()`, `request_snapshot()`,
    `request_rebuild()`, `statistics()`."""

    def __init__(self, sim, real_time_factor=1.0, callbacks=None, clock=time.monotonic,
                 snapshot_period=0.0):
        """`callbacks` (`RunnerCallbacks`) are called from the solver thread. `snapshot_period`
        (wall s; 0: only on request) paces the snapshots. `sim` None: `building` passes the
        simulation its thread builds."""
        self._sim = sim
        self._factory = None
        self._built = threading.Event()
        self._go = threading.Event()
        self._build_error = None
        self.warm_up_s = 0.0
        self.expected_cost = None  # the warm-up's `CostEstimate`
        self._clock = clock
        self._callbacks = callbacks or RunnerCallbacks()
        self._last_snapshot = None     # the last one handed out, re-sent while halted
        self._tally = GuardTally()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = None
        # Posted by other threads, taken by the solver thread (all under _lock).
        self._pending_motion = None
        self._pending_reset = False
        self._pending_factory = None
        self._paused = False
        self._factor = float(real_time_factor)
        self._factor_changed = True
        self._snapshot_requested = False
        self._snapshot_period = self._check_period(snapshot_period)
        # Published by the solver thread (under _lock).
        self._stats = {"time": 0.0, "time_ns": 0, "steps": 0, "dt": float("nan"),
                       "achieved_real_time_factor": 0.0, "steps_per_second": 0.0,
                       "behind": False, "paused": False, "error": None, "halted": None,
                       **GuardTally().figures()}
        self._figures = {}

    @classmethod
    def building(cls, factory, real_time_factor=1.0, **options):
        """A runner whose thread first builds its simulation, `factory()`, and warms it up
        (`warm_up`); returns once that is done (`sim`, `warm_up_s`: seconds of the warm-up), and
        raises what the build or the warm-up raised. The thread then waits for `start()`. Every
        numba parallel loop of the run thus starts in this one thread (see the module docstring)."""
        runner = cls(None, real_time_factor, **options)
        runner._factory = factory
        runner._thread = threading.Thread(target=runner._run, name="sph-solver", daemon=True)
        runner._thread.start()
        runner._built.wait()
        if runner._build_error is not None or runner._sim is None:
            runner._thread.join()
            raise runner._build_error or RuntimeError("the solver thread ended while building")
        return runner

    @property
    def sim(self):
        return self._sim

    # ---- called from any thread -------------------------------------------------------------
    def start(self):
        if self._factory is not None:
            self._go.set()
            return
        self._thread = threading.Thread(target=self._run, name="sph-solver", daemon=True)
        self._thread.start()

    def stop(self, timeout=2.0):
        """Ask the thread to end after the current step and wait up to `timeout` s; True if ended."""
        self._stop.set()
        self._wake.set()
        self._go.set()
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    @property
    def running(self):
        return self._thread is not None and self._thread.is_alive()

    def set_gravity(self, vector):
        """Body force (3,) in the container frame, applied before the next step, with a container
        that does not turn."""
        self.set_motion(vector, STILL)

    def set_motion(self, body_force, frame_motion):
        """Body force (3,) at the container origin, container frame, and the container's turning
        (`core.frame.FrameMotion`), applied together before the next step; both stay in force
        through resets and rebuilds until the next input."""
        vector = np.array(body_force, dtype=np.float64)
        if vector.shape != (3,) or not np.all(np.isfinite(vector)):
            raise ValueError(f"gravity must be 3 finite numbers, got {vector!r}")
        if not isinstance(frame_motion, FrameMotion):
            raise TypeError(f"frame_motion must be a core.frame.FrameMotion, got {frame_motion!r}")
        with self._lock:
            self._pending_motion = (vector, frame_motion)

    def request_reset(self):
        """Back to the scene's initial particles and time 0 before the next step (the latest
        gravity input stays in force; the pause state is kept)."""
        with self._lock:
            self._pending_reset = True
        self._wake.set()

    def request_rebuild(self, factory):
        """Build `factory()` (a new simulation) in the solver thread between two steps, warm it up
        and run it from its time 0 in place of the current one (the latest gravity input stays in
        force, the pause state is kept); `on_rebuilt` reports the outcome."""
        with self._lock:
            self._pending_factory = factory
        self._wake.set()

    def set_paused(self, paused):
        with self._lock:
            self._paused = bool(paused)
        self._wake.set()

    def set_real_time_factor(self, factor):
        with self._lock:
            self._factor = float(factor)
            self._factor_changed = True
        self._wake.set()

    @staticmethod
    def _check_period(seconds):
        seconds = float(seconds)
        if not seconds >= 0.0 or seconds == float("inf"):
            raise ValueError(f"snapshot period must be a finite number of seconds >= 0, "
                             f"got {seconds!r}")
        return seconds

    def set_snapshot_period(self, seconds):
        """A snapshot every `seconds` of wall time (0: only on request), from the next step on."""
        seconds = self._check_period(seconds)
        with self._lock:
            self._snapshot_period = seconds
        self._wake.set()

    def request_snapshot(self):
        """Ask for one snapshot; `on_snapshot(snapshot)` is called from the solver thread after the
        step in progress (at once when paused or waiting)."""
        with self._lock:
            self._snapshot_requested = True
        self._wake.set()

    def statistics(self):
        """Pacing figures and the latest state diagnostics (a new dict)."""
        with self._lock:
            return {**self._figures, **self._stats}

    # ---- the solver thread --------------------------------------------------------------------
    def _build(self):
        """`building`'s part in the solver thread; False if the build failed (the error is kept)."""
        try:
            sim = self._factory()
            started = time.monotonic()
            self.expected_cost = warm_up(sim, COST_PROBE_S)
            self.warm_up_s = time.monotonic() - started
            self._sim = sim
        except Exception as error:
            self._build_error = error
            return False
        finally:
            self._built.set()
        return True

    def _run(self):
        if self._factory is not None:
            if not self._build():
                return
            self._go.wait()
            if self._stop.is_set():
                return
        try:
            self._loop()
        except Exception as error:  # report, never die silently
            with self._lock:
                self._stats["error"] = f"{type(error).__name__}: {error}"
            if self._callbacks.on_error is not None:
                self._callbacks.on_error(error)

    def _take_commands(self):
        with self._lock:
            motion, self._pending_motion = self._pending_motion, None
            reset, self._pending_reset = self._pending_reset, False
            factory, self._pending_factory = self._pending_factory, None
            snapshot, self._snapshot_requested = self._snapshot_requested, False
            factor_changed, self._factor_changed = self._factor_changed, False
            self._wake.clear()
            return (motion, reset, factory, snapshot, factor_changed, self._paused, self._factor,
                    self._snapshot_period)

    def _loop(self):
        sim = self._sim
        applied_motion = None     # the latest input (body force, frame motion); survives resets
        anchor_wall, anchor_sim = self._clock(), sim.time
        window_wall, window_sim, window_steps = self._clock(), 0.0, 0
        was_paused = False
        halted = False            # the step raised: no stepping until a reset
        owed = False              # a snapshot came due while the time was behind the last one
        snapshot_due = self._clock()   # wall time of the next paced snapshot
        self._update_figures(sim)
        while not self._stop.is_set():
            (motion, reset, factory, snapshot, factor_changed, paused, factor,
             period) = self._take_commands()
            if factory is not None:
                rebuilt = self._rebuild(factory)
                if rebuilt is not None:
                    sim, reset = rebuilt, True
            if reset:
                sim.reset()
                if applied_motion is not None:
                    sim.gravity, sim.frame_motion = applied_motion
                halted, owed = False, False
                self._last_snapshot = None
                self._set_tally(GuardTally(), halted=None)
                self._update_figures(sim)
                self._applied("reset", sim)
            if motion is not None:
                sim.gravity, sim.frame_motion = motion
                applied_motion = motion
                self._applied("gravity", sim)
            now = self._clock()
            if period > 0.0 and now >= snapshot_due:
                snapshot = True
                # a period after the last one was due, or after the next step if that is past
                snapshot_due = max(snapshot_due + period, now)
            if snapshot or owed:
                owed = not self._hand_out_snapshot(sim, paused, halted)
                now = self._clock()
            if now - window_wall >= STATS_WINDOW_S:
                self._update_stats(sim, window_sim / (now - window_wall),
                                   window_steps / (now - window_wall), paused)
                if not halted:  # a halted state does not change (and may hold a blown-up one)
                    self._update_figures(sim)
                window_wall, window_sim, window_steps = now, 0.0, 0
            stepping = not (paused or halted)
            if not stepping or reset or factor_changed or was_paused:
                anchor_wall, anchor_sim = now, sim.time
            was_paused = not stepping
            longest_wait = MAX_SLEEP_S if period <= 0.0 else min(MAX_SLEEP_S, snapshot_due - now)
            if not stepping:
                self._wake.wait(longest_wait)
                continue
            if factor > 0.0:
                target = anchor_sim + factor * (now - anchor_wall)
                if sim.time >= target:
                    self._wake.wait(min(longest_wait, (sim.time - target) / factor))
                    continue
                if (target - sim.time) / factor > MAX_LAG_S:
                    anchor_wall, anchor_sim = now, sim.time
                    with self._lock:
                        self._stats["behind"] = True
                else:
                    with self._lock:
                        self._stats["behind"] = False
            try:
                window_sim += sim.step()
                window_steps += 1
            except Exception as error:  # a blow-up (or a failing step) halts, it never ends the run
                halted = True
                if not self._take_guard_events(sim):
                    self._halt(sim, error)
            else:
                halted = self._take_guard_events(sim)
            with self._lock:
                self._stats.update(time=sim.time, time_ns=seconds_to_ns(sim.time),
                                   steps=sim.step_count)

    def _rebuild(self, factory):
        """The new simulation, built and warmed up, or None if that failed (reported)."""
        try:
            sim = factory()
            warm_up(sim)
        except Exception as error:
            if self._callbacks.on_rebuilt is not None:
                self._callbacks.on_rebuilt(None, error)
            return None
        self._sim = sim
        if self._callbacks.on_rebuilt is not None:
            self._callbacks.on_rebuilt(sim, None)
        return sim

    def _hand_out_snapshot(self, sim, paused, halted):
        """Hand out a snapshot (the last one again while halted); False if the simulated time is
        behind the last one handed out (after a rollback), so it is owed until the time is back."""
        last = self._last_snapshot
        if halted:
            if last is not None and self._callbacks.on_snapshot is not None:
                self._callbacks.on_snapshot(last)
            return True
        if last is not None and seconds_to_ns(sim.time) < last.time_ns:
            return False
        self._snapshot(sim, paused)
        return True

    def _take_guard_events(self, sim):
        """Drain the guard's events into the tally and `on_guard_event`; True if one paused the
        run (the next step would raise SimulationPaused)."""
        take = getattr(sim, "take_guard_events", None)
        events = take() if take is not None else []
        if not events:
            return False
        tally = GuardTally(self._tally.rollbacks, self._tally.last, self._tally.last_wall)
        for event in events:
            tally.rollbacks += 1
            tally.last, tally.last_wall = event, self._clock()
        self._set_tally(tally)
        self._update_figures(sim)
        for event in events:
            if self._callbacks.on_guard_event is not None:
                self._callbacks.on_guard_event(event)
        paused = any(event.paused for event in events)
        if paused:
            self._halt(sim, None)
        return paused

    def _halt(self, sim, error):
        """Stop stepping: `error` is what the step raised, None when the guard paused the run."""
        if error is None or getattr(sim, "paused", False):
            reason = "paused by the guard: " + (getattr(sim, "pause_reason", "") or str(error))
        else:
            reason = f"{type(error).__name__}: {error}"
        with self._lock:
            self._stats["halted"] = reason
        try:
            self._update_figures(sim)
        except Exception:  # figures of a blown-up state: the ones from before the step stay
            pass
        if self._callbacks.on_halted is not None:
            self._callbacks.on_halted(reason, error)

    def _set_tally(self, tally, **extra):
        with self._lock:
            self._tally = tally
            self._stats.update(tally.figures(), **extra)

    def _applied(self, kind, sim):
        if self._callbacks.on_applied is not None:
            self._callbacks.on_applied(Applied(kind, seconds_to_ns(sim.time), sim.step_count,
                                               sim.gravity, sim.frame_motion))

    def _liquid_outputs(self, sim):
        """(load, liquid state, wrench, probe values) of `sim` now. The wrench is the mean since the
        last snapshot handed out: None for the first one since the start, a reset or a rebuild
        (which clear the last one), the last one's again when no time has passed (paused)."""
        load = sim.container_load()
        last = self._last_snapshot
        wrench = None
        if last is not None and last.load is not None:
            if load.time > last.load.time:
                force, torque = mean_wrench(last.load, load)
                wrench = MeanWrench(last.load.time, load.time, force, torque)
            elif load.time == last.load.time:
                wrench = last.wrench
        probes = sim.probe_values() if getattr(sim, "probes", None) else None
        return load, sim.liquid_state(), wrench, probes

    def _snapshot(self, sim, paused):
        state = sim.state
        load, liquid, wrench, probes = self._liquid_outputs(sim)
        snapshot = Snapshot(time=sim.time, time_ns=seconds_to_ns(sim.time),
                            step_count=sim.step_count, position=state.position,
                            velocity=state.velocity, density=state.density,
                            pressure=state.pressure, gravity=sim.gravity, paused=paused,
                            particle_id=state.particle_id, load=load, liquid=liquid,
                            wrench=wrench, probes=probes)
        self._last_snapshot = snapshot
        if self._callbacks.on_snapshot is not None:
            self._callbacks.on_snapshot(snapshot)

    def _update_stats(self, sim, achieved, steps_per_second, paused):
        with self._lock:
            self._stats.update(achieved_real_time_factor=achieved,
                               steps_per_second=steps_per_second, paused=paused)

    def _update_figures(self, sim):
        figures = dict(sim.diagnostics)
        with self._lock:
            self._figures = figures
            self._stats.update(time=sim.time, time_ns=seconds_to_ns(sim.time),
                               steps=sim.step_count, dt=float(figures.get("dt", float("nan"))))
