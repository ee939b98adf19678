"""The guard: a ring of recent good states, and the rules of rollback, retry, recovery and pause.

After each step the simulation checks the state (CAUSES); on a failure the guard hands back
the last good state to restore and a step scale: the solver retries with its time step (and, where it
has them, its solve tolerances) multiplied by the scale (`scaled_parameters`), and the scale grows back
towards 1 after runs of good steps. Too many failures within a window of simulated time, or a scale
that would fall below its floor, pause the run instead (docs/stability_design.md).
"""
import dataclasses
import math
from collections import deque
from typing import NamedTuple

import numpy as np

# The failure causes a check reports, in the order they are tested.
CAUSES = ("nonfinite", "leak", "speed")
# At most this many doublings of the good steps a growth of the scale waits for (`Guard.failure`).
MAX_BACKOFF = 6


@dataclasses.dataclass(frozen=True)
class GuardSettings:
    """How the guard keeps states and reacts to failures.

    ring_size: good states kept; snapshot_interval: good steps between kept states; retry_scale: the
    factor on the step (and the tolerances) per failure, in (0, 1); min_scale: the smallest scale
    before the run pauses, in (0, 1]; recovery_steps: good steps at one scale before it grows by
    recovery_factor (> 1, capped at 1), doubled for each failure that comes while the scale is
    still below 1; max_failures rollbacks within failure_window_s (s) of simulated time pause the
    run."""

    ring_size: int = 4
    snapshot_interval: int = 5
    retry_scale: float = 0.5
    min_scale: float = 1.0 / 64.0
    recovery_steps: int = 40
    recovery_factor: float = 1.5
    max_failures: int = 8
    failure_window_s: float = 1.0

    def __post_init__(self):
        rules = (("ring_size", self.ring_size >= 1, "an integer >= 1"),
                 ("snapshot_interval", self.snapshot_interval >= 1, "an integer >= 1"),
                 ("retry_scale", 0.0 < self.retry_scale < 1.0, "in (0, 1)"),
                 ("min_scale", 0.0 < self.min_scale <= 1.0, "in (0, 1]"),
                 ("recovery_steps", self.recovery_steps >= 1, "an integer >= 1"),
                 ("recovery_factor", self.recovery_factor > 1.0, "> 1"),
                 ("max_failures", self.max_failures >= 1, "an integer >= 1"),
                 ("failure_window_s", self.failure_window_s > 0.0, "> 0 s"))
        for name, ok, allowed in rules:
            value = getattr(self, name)
            integer = allowed.startswith("an integer")
            if integer and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
                ok = False
            if not integer and not (isinstance(value, (int, float)) and math.isfinite(value)):
                ok = False
            if not ok:
                raise ValueError(f"GuardSettings.{name} must be {allowed}, got {value!r}")


def guard_settings(guard):
    """The `GuardSettings` of Simulation's `guard` argument: None for False/None (off), the defaults
    for True, or the instance itself."""
    if guard is None or guard is False:
        return None
    if guard is True:
        return GuardSettings()
    if isinstance(guard, GuardSettings):
        return guard
    raise TypeError(f"guard must be False, None, True or a GuardSettings, got {guard!r}")


class GuardEvent(NamedTuple):
    """One rollback: the simulated time (s) and step number the failed step reached, its cause (one
    of CAUSES), a sentence with the figures, the step scale after the event, and whether the event
    paused the run."""

    time: float
    step: int
    cause: str
    detail: str
    scale: float
    paused: bool


class Snapshot(NamedTuple):
    """A good state to go back to: the particle arrays (`ParticleState.arrays`), time (s), step count,
    the run's counters and the solver's step state (`solver_step_state`)."""

    arrays: dict
    time: float
    step_count: int
    counters: dict
    solver_state: dict


def solver_step_state(solver):
    """Copies of the attributes a solver carries from step to step (its class's STEP_STATE)."""
    return {name: getattr(solver, name) for name in getattr(solver, "STEP_STATE", ())}


def restore_solver_step_state(solver, saved):
    for name, value in saved.items():
        setattr(solver, name, value)


def scaled_parameters(parameters, scale):
    """`parameters` (a solver's frozen dataclass) with every time-step bound of its TimeStepControl
    and, where it has them, its solve tolerances multiplied by `scale`; `parameters` itself at 1."""
    if scale == 1.0:
        return parameters
    control = parameters.time_step
    control = dataclasses.replace(
        control, fixed=control.fixed * scale, minimum=control.minimum * scale,
        maximum=control.maximum * scale, cfl_factor=control.cfl_factor * scale,
        force_factor=control.force_factor * scale)
    changes = {"time_step": control}
    for name in ("density_tolerance", "divergence_tolerance"):
        if hasattr(parameters, name):
            changes[name] = getattr(parameters, name) * scale
    return dataclasses.replace(parameters, **changes)


def nonfinite_count(position, velocity):
    """Particles with a NaN or Inf in position or velocity ((3, N) arrays); 0 cheaply when none."""
    if np.isfinite(position.sum()) and np.isfinite(velocity.sum()):
        return 0
    return int(np.count_nonzero(~(np.isfinite(position).all(axis=0) & np.isfinite(velocity).all(axis=0))))


class Guard:
    """The guard's bookkeeping for one run: the ring of `Snapshot`s, the step scale, the recent
    failures and the events not yet taken. The simulation takes and restores the states; this class
    decides when."""

    def __init__(self, settings):
        self.settings = settings
        self.reset()

    def reset(self):
        """A new run: no state kept, scale 1, no failure, no pause."""
        self.ring = deque(maxlen=self.settings.ring_size)
        self.scale = 1.0
        self.rollbacks = 0
        self.last_cause = ""
        self.paused = False
        self.pause_reason = ""
        self.events = []
        self._failure_times = deque()
        self._since_snapshot = 0
        self._since_change = 0
        self._retries = 0  # rollbacks to the newest kept state with no snapshot taken since
        self._backoff = 0  # doublings of recovery_steps (`failure`)

    def keep(self, snapshot):
        """Keep `snapshot` as the newest good state."""
        self.ring.append(snapshot)
        self._since_snapshot = 0
        self._retries = 0

    def good_step(self):
        """Count a good step: returns (whether a snapshot is due, whether the scale grew)."""
        self._since_snapshot += 1
        self._since_change += 1
        grew = False
        needed = self.settings.recovery_steps << self._backoff
        if self.scale < 1.0 and self._since_change >= needed:
            self.scale = min(1.0, self.scale * self.settings.recovery_factor)
            self._since_change = 0
            grew = True
        return self._since_snapshot >= self.settings.snapshot_interval, grew

    def failure(self, time, step, cause, detail):
        """A failed step at simulated time `time` (s), step number `step`: records the event and
        returns the `Snapshot` to restore (the newest good state; the one before it when a retry
        from the newest has failed already). The scale shrinks, or the run pauses."""
        s = self.settings
        self.rollbacks += 1
        self.last_cause = cause
        self._failure_times.append(time)
        while self._failure_times and self._failure_times[0] < time - s.failure_window_s:
            self._failure_times.popleft()
        # a second failure from the same kept state: the seed of the failure may be in that state
        # already (a compression that a smaller step only corrects harder), so go back one further
        if self._retries >= 1 and len(self.ring) > 1:
            self.ring.pop()
            self._retries = 0
        self._retries += 1
        # a failure while the scale is still recovering: the scale it grew to was too large, so
        # the next growths wait twice as long (a step asked far too large then rolls back ever
        # more rarely instead of at a fixed rate); a failure at full scale starts afresh
        self._backoff = min(self._backoff + 1, MAX_BACKOFF) if self.scale < 1.0 else 0
        scale = self.scale * s.retry_scale
        if len(self._failure_times) >= s.max_failures:
            self.paused = True
            self.pause_reason = (
                f"paused after {len(self._failure_times)} rollbacks within {s.failure_window_s:g} s "
                f"of simulated time (the last at t = {time:.4g} s, step {step}: {detail})")
        elif scale < s.min_scale * (1.0 - 1e-9):
            self.paused = True
            self.pause_reason = (
                f"paused at t = {time:.4g} s (step {step}): the step would fall below "
                f"{s.min_scale:g} of its normal size ({detail})")
        else:
            self.scale = scale
        self._since_change = 0
        self._since_snapshot = 0
        self.events.append(GuardEvent(float(time), int(step), cause, detail, self.scale, self.paused))
        return self.ring[-1]

    def take_events(self):
        events, self.events = self.events, []
        return events
