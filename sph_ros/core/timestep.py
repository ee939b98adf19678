"""Adaptive time step and the integrator's halves.

The step is the largest the stability conditions allow (h = kernel support radius):
    CFL        dt <= lambda h / (c0 + v_max)   (incompressible solvers: lambda h / v_max)
    force      dt <= lambda_F sqrt(h / a_max)  (lambda_F = 0.25; dfsph 0.1, see the scene key)
    viscous    dt <= 0.125 h^2 / nu
    wall       dt <= d_max / v_max   (d_max: a share of the container's thinnest wall)
    capillary  dt <= sqrt(rho_0 h^3 / (2 pi sigma))   (with surface tension; Brackbill et al. 1992)
clamped to [dt_min, dt_max] (Monaghan 1992; Becker & Teschner 2007; SPlisHSPlasH for lambda).
"""
import math
from dataclasses import dataclass

import numba as nb


@dataclass(frozen=True)
class TimeStepControl:
    """Settings of the adaptive step (SI units). `fixed`: the step when `adaptive` is false."""

    adaptive: bool
    fixed: float
    cfl_factor: float
    minimum: float
    maximum: float
    support: float  # h, m
    speed_of_sound: float  # c0, m/s (0 for an incompressible solver)
    kinematic_viscosity: float  # nu of an explicit viscosity term, m^2/s (0: none)
    force_factor: float = 0.25  # lambda_F of the force condition dt <= lambda_F sqrt(h / a_max)
    # the farthest a particle may move in one step, m (0: no limit): the walls' rule puts a particle
    # that ends a step in wall material on the nearest face, so one that crossed more than half a
    # wall would come out on its outside
    max_displacement: float = 0.0
    capillary: float = 0.0  # sigma / rho_0 of a surface tension, m^3/s^2 (0: none)

    def step(self, max_speed, max_acceleration):
        """dt for the largest particle speed (m/s) and acceleration (m/s^2, gravity included)."""
        if not self.adaptive:
            return self.fixed
        h = self.support
        dt = self.maximum
        signal = self.speed_of_sound + max_speed
        if signal > 0.0:
            dt = min(dt, self.cfl_factor * h / signal)
        if max_acceleration > 0.0:
            dt = min(dt, self.force_factor * math.sqrt(h / max_acceleration))
        if self.max_displacement > 0.0 and max_speed > 0.0:
            dt = min(dt, self.max_displacement / max_speed)
        if self.kinematic_viscosity > 0.0:
            dt = min(dt, 0.125 * h * h / self.kinematic_viscosity)
        if self.capillary > 0.0:
            dt = min(dt, math.sqrt(h * h * h / (2.0 * math.pi * self.capillary)))
        return max(dt, self.minimum)


@nb.njit(cache=True, nogil=True)
def max_norm(vectors):
    """max_i |v_i| of a (3, N) array (serial: deterministic and cheap next to a neighbour pass)."""
    best = 0.0
    for i in range(vectors.shape[1]):
        s = vectors[0, i] * vectors[0, i] + vectors[1, i] * vectors[1, i] + vectors[2, i] * vectors[2, i]
        if s > best:
            best = s
    return math.sqrt(best)


@nb.njit(cache=True, nogil=True)
def max_norm_shifted(vectors, shift):
    """max_i |v_i + shift| for (3, N) vectors and a (3,) shift (an acceleration plus gravity)."""
    best = 0.0
    for i in range(vectors.shape[1]):
        x = vectors[0, i] + shift[0]
        y = vectors[1, i] + shift[1]
        z = vectors[2, i] + shift[2]
        s = x * x + y * y + z * z
        if s > best:
            best = s
    return math.sqrt(best)


@nb.njit(cache=True, nogil=True)
def max_predicted_speed(velocity, acceleration, body_acceleration, dt):
    """max_i |v_i + dt (a_i + g)|: the speed a particle will have after a step of dt."""
    best = 0.0
    for i in range(velocity.shape[1]):
        x = velocity[0, i] + dt * (acceleration[0, i] + body_acceleration[0])
        y = velocity[1, i] + dt * (acceleration[1, i] + body_acceleration[1])
        z = velocity[2, i] + dt * (acceleration[2, i] + body_acceleration[2])
        s = x * x + y * y + z * z
        if s > best:
            best = s
    return math.sqrt(best)


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def kick(velocity, acceleration, body_acceleration, dt):
    """v += dt (a + g)."""
    gx, gy, gz = body_acceleration[0], body_acceleration[1], body_acceleration[2]
    for i in nb.prange(velocity.shape[1]):
        velocity[0, i] += (acceleration[0, i] + gx) * dt
        velocity[1, i] += (acceleration[1, i] + gy) * dt
        velocity[2, i] += (acceleration[2, i] + gz) * dt


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def drift(position, velocity, dt):
    """x += dt v."""
    for i in nb.prange(position.shape[1]):
        position[0, i] += velocity[0, i] * dt
        position[1, i] += velocity[1, i] * dt
        position[2, i] += velocity[2, i] * dt


@nb.njit(cache=True, nogil=True)
def mean(values):
    """Average of a 1-D array, summed serially (the same value for any thread count)."""
    total = 0.0
    for i in range(values.shape[0]):
        total += values[i]
    return total / max(values.shape[0], 1)
