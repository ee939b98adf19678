"""Spilled and leaked: liquid that leaves an open container through its opening is removed and counted
as spilled (and never meets the distance field grid's top face); a particle found through a wall is
removed and counted as leaked; a closed container never spills."""
import numpy as np
import pytest

from sph_ros.core.boundary import KEPT, LEAKED, SPILLED, WallResponse, collide
from sph_ros.scene import build_scene
from sph_ros.simulation import Simulation


@pytest.mark.parametrize("scene, closed, rim", [("tank", False, 0.3), ("glass", False, 0.11),
                                                 ("l_tank", False, 0.125),
                                                 ("sealed_tank", True, 0.3), ("bottle", True, None)])
def test_the_distance_field_knows_its_rim_and_whether_it_is_closed(scene, closed, rim):
    """Open vessels have inside nodes above their rim (the column over the opening); a box with a lid
    and a mesh that encloses the fluid have none."""
    field = build_scene(scene, {"particle_spacing": 0.02} if "tank" in scene else None).distance_field
    assert field.closed is closed
    assert field.opening.is_open is (not closed)
    if rim is not None:
        assert field.rim_height == pytest.approx(rim)


def _tank_walls():
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    boundary = sim.solver.boundary
    return boundary.distance_field, boundary.grid, boundary.interior


def _collide(field, grid, interior, points, velocities, opening=None, over_rim=None):
    position = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    velocity = np.ascontiguousarray(np.asarray(velocities, dtype=np.float64).T)
    escaped = np.full(position.shape[1], 99, dtype=np.uint8)
    over_rim = np.zeros(position.shape[1]) if over_rim is None else over_rim
    collide(position, velocity, field.arrays, WallResponse(0.0, 0.0), grid.geometry, interior,
            field.opening if opening is None else opening, escaped, over_rim)
    return position, velocity, escaped


def test_the_wall_rule_tells_spilled_from_leaked():
    """The tank's walls span |x| <= 0.21, |y| <= 0.11, z >= -0.01 with the rim at z = 0.3 and the
    grid's top at 0.465: a particle above the grid's top is spilled and left where it is (the top is
    no wall); one off the interior over the rim is spilled; one beside the tank below its rim, in
    the floor's exterior or off a side face of the grid is leaked; one in the cavity or in the
    column over the opening stays. The same points in a field said to be closed all leak."""
    field, grid, interior = _tank_walls()
    top = field.upper[2]
    points = [(0.0, 0.0, top + 0.01),        # above the grid's top
              (0.0, 0.0, 0.40),              # in the column over the opening
              (0.0, 0.0, 0.10),              # in the cavity
              (0.215, 0.0, 0.31),            # over the rim, outside the walls
              (0.0, 0.118, 0.305),           # over the rim, outside the walls
              (0.218, 0.0, 0.15),            # beside the tank, below the rim
              (0.0, 0.0, -0.018),            # under the floor
              (0.25, 0.0, 0.10),             # off the grid's side, below the rim
              (0.25, 0.0, 0.35)]             # off the grid's side, above the rim
    velocities = [(0.0, 0.0, 2.0)] * len(points)
    position, velocity, escaped = _collide(field, grid, interior, points, velocities)
    assert escaped.tolist() == [SPILLED, KEPT, KEPT, SPILLED, SPILLED, LEAKED, LEAKED, LEAKED,
                                SPILLED]
    np.testing.assert_array_equal(position[:, 0], points[0])  # not pushed back under the top
    np.testing.assert_array_equal(velocity[:, 0], velocities[0])  # nor reflected
    closed = field.opening._replace(is_open=False)
    _, _, escaped = _collide(field, grid, interior, points, velocities, closed)
    assert escaped.tolist() == [LEAKED, KEPT, KEPT, LEAKED, LEAKED, LEAKED, LEAKED, LEAKED, LEAKED]


def test_a_particle_through_a_wall_is_removed_as_leaked_not_spilled():
    """With the guard off, a particle put beside the tank below its rim leaves the run at the next
    step and is counted in leaked_count; nothing is spilled."""
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    start = sim.particle_count
    sim.step()
    state = sim.raw_state
    state.position[:, 0] = (0.225, 0.0, 0.1)
    state.velocity[:, 0] = 0.0
    sim.step()
    d = sim.diagnostics
    assert (d["leaked_count"], d["spilled_count"], d["particles"]) == (1, 0, start - 1)


@pytest.mark.parametrize("gravity", [9.81, 29.4])
def test_a_flipped_tank_spills_everything_through_its_opening(gravity):
    """The coarse tank at rest for 0.3 s, then gravity turned upwards: the liquid falls out through
    the opening and leaves the run as spilled, all of it within a second; nothing leaks, no
    particle ever goes past the grid's top or hangs in the headroom, and the run never blows up."""
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02})
    start = sim.particle_count
    top = sim.scene.distance_field.upper[2]
    sim.advance(0.3)
    sim.gravity = (0.0, 0.0, gravity)
    highest = 0.0
    while sim.particle_count and sim.time < 1.3:
        sim.step()
        if sim.particle_count:
            highest = max(highest, sim.raw_state.position[2].max())
    d = sim.diagnostics
    assert sim.time < 1.3
    assert (d["particles"], d["spilled_count"], d["leaked_count"]) == (0, start, 0)
    assert highest <= top


def test_a_closed_container_turned_over_keeps_every_particle():
    """The coarse sealed tank turned upside down: the liquid falls onto the lid and stays; count
    and mass are conserved and nothing is spilled or leaked."""
    sim = Simulation.from_scene("sealed_tank", {"particle_spacing": 0.02})
    start = sim.particle_count
    sim.advance(0.2)
    sim.gravity = (0.0, 0.0, 9.81)
    sim.advance(0.8)
    d = sim.diagnostics
    assert (d["particles"], d["spilled_count"], d["leaked_count"]) == (start, 0, 0)
    assert sim.raw_state.position[2].min() > 0.15  # it did fall onto the lid


def test_the_wall_rule_remembers_a_particle_that_went_over_the_rim():
    """One particle of the coarse tank (+y wall: 0.1 <= y <= 0.11, rim 0.3, field cell 5 mm) seen
    step after step with its carried over_rim flag: on the wall's top it is kept and flagged; beside
    the outer face below the rim band it still counts as inside (the near-wall rule) and stays
    flagged; further out it is off the interior and spilled. The same last point without the flag
    (a particle through the wall) is leaked, and so is a flagged particle in a closed container. A
    flagged particle back in the cavity below the band, near a wall or deep inside (a skipped cell),
    is unflagged, and off the interior beside the wall again it is leaked."""
    field, grid, interior = _tank_walls()
    still = [(0.0, 0.0, 0.0)]
    over_rim = np.zeros(1)
    path = [((0.0, 0.106, 0.3005), KEPT, 1.0),   # on the wall's top
            ((0.0, 0.1115, 0.27), KEPT, 1.0),    # beside the outer face, 1.5 mm out
            ((0.0, 0.1165, 0.20), SPILLED, 1.0)]  # off the interior, far below the rim
    for point, kind, flag in path:
        _, _, escaped = _collide(field, grid, interior, [point], still, over_rim=over_rim)
        assert (escaped[0], over_rim[0]) == (kind, flag), point
    _, _, escaped = _collide(field, grid, interior, [path[-1][0]], still)
    assert escaped[0] == LEAKED
    closed = field.opening._replace(is_open=False)
    _, _, escaped = _collide(field, grid, interior, [path[-1][0]], still, closed, np.ones(1))
    assert escaped[0] == LEAKED
    for back in [(0.0, 0.092, 0.20), (0.0, 0.0, 0.10)]:  # near the inner face; deep inside
        over_rim = np.ones(1)
        _, _, escaped = _collide(field, grid, interior, [back], still, over_rim=over_rim)
        assert (escaped[0], over_rim[0]) == (KEPT, 0.0), back
        _, _, escaped = _collide(field, grid, interior, [path[-1][0]], still, over_rim=over_rim)
        assert escaped[0] == LEAKED
    cell = np.floor((np.array([0.0, 0.0, 0.10]) - grid.origin) / grid.cell_size).astype(int)
    assert interior[cell[0] + grid.dims[0] * (cell[1] + grid.dims[1] * cell[2])]


@pytest.mark.parametrize("guard", [False, True])
def test_liquid_that_runs_over_the_rim_and_down_the_outside_is_spilled(guard):
    """A particle of the coarse tank (wcsph) put on the +y wall's top and moving slowly outwards
    slides off the edge and falls down the wall's outer face, close to it (so counted as inside)
    until well below the rim band; it is then removed as spilled, not leaked, and the guard does
    not roll back."""
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02, "solver": "wcsph"}, guard=guard)
    sim.step()
    state = sim.raw_state
    k = int(np.argmax(state.particle_id == 0))
    state.position[:, k] = (0.0, 0.108, 0.302)
    state.velocity[:, k] = (0.0, 0.05, 0.0)
    start = sim.particle_count
    beside_below_rim = False
    while 0 in sim.raw_state.particle_id and sim.time < 0.5:
        sim.step()
        state = sim.raw_state
        if 0 in state.particle_id:
            y, z = state.position[1:, int(np.argmax(state.particle_id == 0))]
            beside_below_rim |= bool(0.11 < y < 0.11 + 0.004 and z < 0.29)
    d = sim.diagnostics
    assert beside_below_rim and sim.time < 0.5
    assert (d["spilled_count"], d["leaked_count"], d["rollbacks"], d["particles"]) == \
        (1, 0, 0, start - 1)


@pytest.mark.parametrize("guard", [False, True])
def test_a_particle_pushed_through_a_side_wall_below_the_rim_leaks(guard):
    """The coarse tank (dfsph) at a fixed 5 ms step: its particle nearest the +x wall (at x = 0.19,
    z = 0.05) given 5 m/s towards it crosses the 1 cm wall within one step. With the guard off it
    is removed as leaked; with the guard on the step is rolled back (cause leak) and nothing is
    removed."""
    sim = Simulation.from_scene("tank", {"particle_spacing": 0.02, "adaptive_time_step": False,
                                         "time_step": 0.005}, guard=guard)
    for _ in range(6):
        sim.step()
    state = sim.raw_state
    k = int(np.argmax(state.position[0]))
    assert state.position[2, k] < 0.1
    state.velocity[:, k] = (5.0, 0.0, 0.0)
    start = sim.particle_count
    dt = sim.step()
    d = sim.diagnostics
    if not guard:
        assert (d["leaked_count"], d["spilled_count"], d["particles"]) == (1, 0, start - 1)
    else:
        events = sim.take_guard_events()
        assert dt == 0.0 and [event.cause for event in events] == ["leak"]
        assert (d["leaked_count"], d["spilled_count"], d["particles"], d["rollbacks"]) == \
            (0, 0, start, 1)
