"""The container frame's own turning, and the liquid's load on the container.

The simulation runs in the container frame. The body force per mass `g_b` given to a solver is the
one at the container origin: gravity minus the origin's acceleration, in container coordinates. When
the container also turns at angular velocity w (rad/s) with angular acceleration dw/dt (rad/s^2), both
in container coordinates, a particle at r (m, from the origin) moving at v (m/s, relative to the
container) feels besides g_b the Euler, centrifugal and Coriolis accelerations of a non-inertial
frame (Landau & Lifshitz, Mechanics, section 39, eq. 39.7):

    a_frame = -dw/dt x r - w x (w x r) - 2 w x v

The Coriolis term is applied as the exact-length Cayley rotation of v by -2 w dt (a rotation does
no work, as the Coriolis force does none), the others explicitly with the step's kick.

The load: fluid-fluid forces of every solver here come in equal and opposite pairs along the line of
centres (symmetric pressure and viscosity forms), so they cancel in the liquid's momentum and angular
momentum. What is left of the liquid's rate of change of momentum after the body and frame forces is
the walls' force on it; the liquid's force on the container is its opposite (docs/robot_loop_design.md).
"""
from dataclasses import dataclass, field

import numba as nb
import numpy as np


def _vector(name, value):
    vector = np.array(value, dtype=np.float64).reshape(-1)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    vector.setflags(write=False)
    return vector


@dataclass(frozen=True)
class FrameMotion:
    """The container's turning, container coordinates: `angular_velocity` w (rad/s) and
    `angular_acceleration` dw/dt (rad/s^2)."""

    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angular_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "angular_velocity", _vector("angular_velocity",
                                                             self.angular_velocity))
        object.__setattr__(self, "angular_acceleration", _vector("angular_acceleration",
                                                                 self.angular_acceleration))

    @property
    def turning(self):
        """Whether any fictitious term is non-zero."""
        return bool(np.any(self.angular_velocity) or np.any(self.angular_acceleration))

    def acceleration_at(self, point, velocity=(0.0, 0.0, 0.0)):
        """a_frame (3,) m/s^2 at `point` (m) for relative `velocity` (m/s), Coriolis exact in the
        limit dt -> 0: for a reference point's conversion and for tests."""
        w, dw = self.angular_velocity, self.angular_acceleration
        r, v = np.asarray(point, dtype=np.float64), np.asarray(velocity, dtype=np.float64)
        return -np.cross(dw, r) - np.cross(w, np.cross(w, r)) - 2.0 * np.cross(w, v)


STILL = FrameMotion()


@nb.njit(cache=True, nogil=True)
def _add_frame_accelerations(position, velocity, w, dw, dt, acceleration, impulse):
    """acceleration += a_frame; impulse[0:3] += sum a_frame, impulse[3:6] += sum r x a_frame (per
    unit mass: times m dt later). Serial, so the sums do not depend on the thread count."""
    b0, b1, b2 = -w[0] * dt, -w[1] * dt, -w[2] * dt
    cayley = 2.0 / (1.0 + b0 * b0 + b1 * b1 + b2 * b2)
    for i in range(position.shape[1]):
        x, y, z = position[0, i], position[1, i], position[2, i]
        vx, vy, vz = velocity[0, i], velocity[1, i], velocity[2, i]
        # -dw x r
        ax = -(dw[1] * z - dw[2] * y)
        ay = -(dw[2] * x - dw[0] * z)
        az = -(dw[0] * y - dw[1] * x)
        # -w x (w x r)
        cx = w[1] * z - w[2] * y
        cy = w[2] * x - w[0] * z
        cz = w[0] * y - w[1] * x
        ax -= w[1] * cz - w[2] * cy
        ay -= w[2] * cx - w[0] * cz
        az -= w[0] * cy - w[1] * cx
        # Coriolis: (Cayley(b) v - v) / dt with b = -w dt, i.e. v' = v + c (b x v + b x (b x v))
        px = b1 * vz - b2 * vy
        py = b2 * vx - b0 * vz
        pz = b0 * vy - b1 * vx
        qx = b1 * pz - b2 * py
        qy = b2 * px - b0 * pz
        qz = b0 * py - b1 * px
        ax += cayley * (px + qx) / dt
        ay += cayley * (py + qy) / dt
        az += cayley * (pz + qz) / dt
        acceleration[0, i] += ax
        acceleration[1, i] += ay
        acceleration[2, i] += az
        impulse[0] += ax
        impulse[1] += ay
        impulse[2] += az
        impulse[3] += y * az - z * ay
        impulse[4] += z * ax - x * az
        impulse[5] += x * ay - y * ax


def frame_vectors(frame_motion):
    """(w, dw/dt) of `frame_motion`, zeros for None: for passes that take the frame as arrays."""
    motion = STILL if frame_motion is None else frame_motion
    return motion.angular_velocity, motion.angular_acceleration


def add_frame_accelerations(frame_motion, state, acceleration, dt, impulse=None):
    """Add `frame_motion`'s fictitious accelerations for a step of `dt` (s) to `acceleration`
    (3, N) m/s^2, the array the step's kick applies; nothing when the frame does not turn (or is
    None). `impulse` (6,), if given, receives the sums of a_frame and r x a_frame over particles."""
    if frame_motion is None or not frame_motion.turning or state.count == 0:
        return
    scratch = np.zeros(6) if impulse is None else impulse
    _add_frame_accelerations(state.position, state.velocity, frame_motion.angular_velocity,
                             frame_motion.angular_acceleration, float(dt), acceleration, scratch)


@nb.njit(cache=True, nogil=True)
def moment_sums(position, velocity, out):
    """out[0:3] = sum v, out[3:6] = sum r x v, out[6:9] = sum r (per unit mass). Serial: the same
    sums for any thread count."""
    out[:] = 0.0
    for i in range(position.shape[1]):
        x, y, z = position[0, i], position[1, i], position[2, i]
        vx, vy, vz = velocity[0, i], velocity[1, i], velocity[2, i]
        out[0] += vx
        out[1] += vy
        out[2] += vz
        out[3] += y * vz - z * vy
        out[4] += z * vx - x * vz
        out[5] += x * vy - y * vx
        out[6] += x
        out[7] += y
        out[8] += z


@dataclass(frozen=True)
class ContainerLoad:
    """The liquid's push on the container since the simulation's time 0, container frame, about its
    origin: `impulse` (N s) and `angular_impulse` (N m s), at simulated `time` (s). The mean wrench
    over an interval is the difference of two loads over the time between them (`mean_wrench`)."""

    time: float
    impulse: np.ndarray
    angular_impulse: np.ndarray


def mean_wrench(earlier, later):
    """(force (3,) N, torque (3,) N m): the mean wrench the liquid exerts on the container between
    two `ContainerLoad`s; ValueError if `later` is not after `earlier`."""
    span = later.time - earlier.time
    if not span > 0.0:
        raise ValueError(f"the loads must be at increasing times, got {earlier.time} and {later.time}")
    return ((later.impulse - earlier.impulse) / span,
            (later.angular_impulse - earlier.angular_impulse) / span)


class LoadLedger:
    """What the walls have given the liquid: the running sums that `ContainerLoad` is made of.

    Wall impulse on the liquid from 0 to t = (momentum now + momentum of the particles removed
    since) - momentum at 0 - the body and frame forces' impulse; the same for angular momentum about
    the origin. All per unit mass until `load` multiplies by the particle mass."""

    def __init__(self, particle_mass):
        self.particle_mass = float(particle_mass)
        self._sums = np.zeros(9)
        self.reset(None)

    def reset(self, state):
        """Start the ledger at `state` (None: an empty liquid)."""
        self.initial = np.zeros(6) if state is None else self.moments(state)[:6].copy()
        self.removed = np.zeros(6)
        self.body = np.zeros(6)

    def moments(self, state):
        moment_sums(state.position, state.velocity, self._sums)
        return self._sums

    def step_start(self, state):
        """(particle count, sum of positions (3,)) at a step's start, for `account_step`."""
        return state.count, self.moments(state)[6:9].copy()

    def account_step(self, start, body_acceleration, frame_impulse, dt):
        """Account one step's body impulse: g_b (3,) on every particle at its position at the step's
        start (`start`, from `step_start`), and the frame terms' sums (`frame_impulse` (6,), from
        `add_frame_accelerations`), over `dt` (s)."""
        count, first_moment = start
        g = np.asarray(body_acceleration, dtype=np.float64)
        self.body[:3] += dt * (count * g + frame_impulse[:3])
        self.body[3:] += dt * (np.cross(first_moment, g) + frame_impulse[3:])

    def particles_removed(self, state, gone):
        """Keep the momentum of the particles about to leave (bool mask `gone`)."""
        position, velocity = state.position[:, gone], state.velocity[:, gone]
        self.removed[:3] += velocity.sum(axis=1)
        self.removed[3:] += np.cross(position.T, velocity.T).sum(axis=0)

    def values(self):
        """(initial, removed, body) copies: what a rollback restores."""
        return self.initial.copy(), self.removed.copy(), self.body.copy()

    def restore(self, values):
        self.initial, self.removed, self.body = (v.copy() for v in values)

    def load(self, state, time):
        """The `ContainerLoad` at `time`: minus the walls' impulse on the liquid, times m."""
        now = self.moments(state)[:6]
        wall_on_liquid = now + self.removed - self.initial - self.body
        on_container = -self.particle_mass * wall_on_liquid
        return ContainerLoad(float(time), on_container[:3].copy(), on_container[3:].copy())
