"""The turning container's fictitious accelerations (core/frame.py) and the liquid's load on the
container, through the Python API."""
import numpy as np
import pytest

from sph_ros.core.frame import FrameMotion, add_frame_accelerations, mean_wrench
from sph_ros.core.grid import NeighbourGrid
from sph_ros.core.state import ParticleState
from sph_ros.simulation import Simulation

G = 9.81


def small_state(rng, n=50):
    grid = NeighbourGrid.covering(np.full(3, -1.0), np.full(3, 1.0), 0.1)
    return ParticleState(rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(-1.0, 1.0, (n, 3)), grid)


def test_the_pass_adds_euler_centrifugal_and_coriolis_as_the_formula_gives():
    rng = np.random.default_rng(1)
    state = small_state(rng)
    motion = FrameMotion(angular_velocity=(0.3, -1.2, 2.0), angular_acceleration=(1.5, 0.2, -0.7))
    acceleration = np.zeros((3, state.count))
    impulse = np.zeros(6)
    dt = 1e-7  # the Cayley form of the Coriolis term tends to -2 w x v as dt -> 0
    add_frame_accelerations(motion, state, acceleration, dt, impulse)
    expected = np.array([motion.acceleration_at(r, v) for r, v in
                         zip(state.position.T, state.velocity.T)])
    np.testing.assert_allclose(acceleration.T, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(impulse[:3], acceleration.sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(impulse[3:], np.cross(state.position.T, acceleration.T).sum(axis=0),
                               rtol=1e-12, atol=1e-12)


def test_the_coriolis_kick_turns_a_velocity_without_changing_its_length():
    rng = np.random.default_rng(2)
    state = small_state(rng)
    motion = FrameMotion(angular_velocity=(0.0, 0.0, 20.0))
    state.position[:] = 0.0  # no centrifugal term at the origin: Coriolis alone
    acceleration = np.zeros((3, state.count))
    dt = 0.01  # a large step: 2 w dt = 0.4 rad
    speed = np.linalg.norm(state.velocity, axis=0)
    add_frame_accelerations(motion, state, acceleration, dt)
    after = state.velocity + dt * acceleration
    np.testing.assert_allclose(np.linalg.norm(after, axis=0), speed, rtol=1e-12)
    angle = np.arctan2(after[1], after[0]) - np.arctan2(state.velocity[1], state.velocity[0])
    turned = np.angle(np.exp(1j * angle))
    # Cayley: 2 atan(w dt) clockwise for w along +z (Coriolis turns a velocity against w)
    moving = np.hypot(state.velocity[0], state.velocity[1]) > 1e-3
    np.testing.assert_allclose(turned[moving], -2.0 * np.arctan(20.0 * dt), rtol=1e-9)


def test_a_still_frame_adds_nothing_and_bad_vectors_are_refused():
    rng = np.random.default_rng(3)
    state = small_state(rng)
    acceleration = np.zeros((3, state.count))
    add_frame_accelerations(FrameMotion(), state, acceleration, 1e-3)
    assert not acceleration.any()
    with pytest.raises(ValueError, match="angular_velocity must be 3 finite numbers"):
        FrameMotion(angular_velocity=(0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="angular_acceleration must be 3 finite numbers"):
        FrameMotion(angular_acceleration=(1.0, 2.0))


def settled(overrides):
    sim = Simulation.from_scene("hydrostatic", {"solver": "dfsph", "particle_spacing": 0.01,
                                                **overrides})
    sim.advance(0.6)
    return sim


def test_a_settled_column_pushes_down_with_its_weight_and_the_torque_of_its_centre():
    sim = settled({"gravity": [1.0, 0.0, -9.76]})  # tilted: the centre of mass gives a torque
    earlier = sim.container_load()
    sim.advance(0.3)
    force, torque = mean_wrench(earlier, sim.container_load())
    liquid = sim.liquid_state()
    weight = liquid.mass * sim.gravity
    assert liquid.mass == pytest.approx(1000.0 * 0.1 * 0.1 * 0.1, rel=1e-3)
    np.testing.assert_allclose(force, weight, atol=0.01 * np.linalg.norm(weight))
    expected_torque = np.cross(liquid.center_of_mass, weight)
    assert np.linalg.norm(torque - expected_torque) < 0.02 * np.linalg.norm(weight) * 0.05
    assert abs(expected_torque[1]) > 0.01  # the tilt's lever is there to be matched


def test_a_spun_column_climbs_the_walls_only_with_the_rotating_frame():
    rise = {}
    for rotating in (True, False):
        sim = Simulation.from_scene("hydrostatic", {
            "solver": "dfsph", "particle_spacing": 0.01, "rotating_frame": rotating})
        sim.frame_motion = FrameMotion(angular_velocity=(0.0, 0.0, 12.0))
        sim.advance(0.6)
        p = sim.state.position
        r = np.hypot(p[:, 0], p[:, 1])
        rise[rotating] = p[r > 0.04, 2].max() - p[r < 0.02, 2].max()
    # w^2 R^2 / (2 g) is 3.7 cm at the tank's side (R = 0.05 m) against 1 cm particles
    assert rise[True] > 0.015
    assert abs(rise[False]) < 0.006
