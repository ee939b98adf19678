"""The cell grid finds exactly the brute-force neighbour sets."""
import numpy as np
import pytest

from sph_ros.core import grid as grid_module
from sph_ros.core.grid import (CellSorter, ForwardSearch, NeighbourGrid, NeighbourList,
                               find_forward_neighbours, find_forward_neighbours_branching,
                               neighbour_pairs, occupied_around, transpose_forward)


def brute_force_pairs(points, radius):
    difference = points[:, None, :] - points[None, :, :]
    close = np.einsum("ijk,ijk->ij", difference, difference) < radius * radius
    np.fill_diagonal(close, False)
    return set(zip(*np.nonzero(close)))


def grid_pairs(points, grid, radius, width=40):
    sorter = CellSorter(grid, len(points))
    position = np.ascontiguousarray(points.T)
    sorter.sort(position)
    order = sorter.order
    sorted_position = np.ascontiguousarray(position[:, order])
    pairs = neighbour_pairs(sorted_position, sorter.sorted_cell, sorter.cell_start, grid.dims, radius,
                            width)
    return {(int(order[i]), int(order[j])) for i, j in pairs}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_neighbours_equal_brute_force(seed):
    """The grid's pairs equal the brute-force pairs, points on cell borders, grid corners and off
    the grid included."""
    rng = np.random.default_rng(seed)
    h = 0.1
    lower, upper = np.array([0.0, 0.0, 0.0]), np.array([0.55, 0.4, 0.3])
    random_points = rng.uniform(lower, upper, size=(1200, 3))
    # points exactly on cell borders, on the grid's faces and corners, and a few outside the grid
    border = rng.integers(0, 6, size=(200, 3)) * h
    border = np.minimum(border, upper)
    corners = np.array([[x, y, z] for x in (0.0, 0.55) for y in (0.0, 0.4) for z in (0.0, 0.3)])
    outside = rng.uniform(lower - 0.25, upper + 0.25, size=(100, 3))
    points = np.vstack([random_points, border, corners, outside])
    grid = NeighbourGrid.covering(lower, upper, h)
    expected = brute_force_pairs(points, h)
    found = grid_pairs(points, grid, h)
    assert len(expected) > 5000
    assert found == expected


def test_rows_that_start_too_narrow_grow_and_lose_nothing():
    """Lists started at any row width, one that a particle's candidates overflow by exactly one
    included, grow to hold the brute-force neighbour sets."""
    rng = np.random.default_rng(5)
    h = 0.1
    points = rng.uniform(0.0, 0.4, size=(400, 3))
    grid = NeighbourGrid.covering([0, 0, 0], [0.4, 0.4, 0.4], h)
    expected = brute_force_pairs(points, h)
    counts = np.bincount([i for i, _ in expected], minlength=len(points))
    for width in range(1, int(counts.max()) + 3):
        assert grid_pairs(points, grid, h, width) == expected, width


def test_rows_against_other_targets_lose_nothing_at_any_starting_width():
    """`NeighbourList.find` (the neighbours among other points, as the wall list) holds exactly the
    brute-force sets at every starting width, a row that fits its neighbours exactly included."""
    rng = np.random.default_rng(3)
    h = 0.1
    lower, upper = np.zeros(3), np.array([0.5, 0.4, 0.3])
    grid = NeighbourGrid.covering(lower, upper, h)

    def sorted_points(count):
        points = rng.uniform(lower, upper, size=(count, 3))
        sorter = CellSorter(grid, count)
        position = np.ascontiguousarray(points.T)
        sorter.sort(position)
        return np.ascontiguousarray(position[:, sorter.order]), sorter

    position, sorter = sorted_points(300)
    targets, target_sorter = sorted_points(900)
    difference = position.T[:, None, :] - targets.T[None, :, :]
    close = np.einsum("ijk,ijk->ij", difference, difference) < h * h
    expected = [set(np.nonzero(row)[0]) for row in close]
    widest = max(len(row) for row in expected)
    for width in range(1, widest + 3):
        found = NeighbourList(width).find(position, sorter.sorted_cell, grid.dims, targets,
                                          target_sorter.cell_start, h)
        assert found.width > widest
        for i, row in enumerate(expected):
            assert set(found.index[i, :found.count[i]]) == row, (width, i)
    # targets in one corner (as walls): the particles with no target cell around them are skipped
    corner, corner_sorter = sorted_points(900)
    corner = np.ascontiguousarray(corner * 0.25)
    corner_sorter.sort(corner)
    corner = np.ascontiguousarray(corner[:, corner_sorter.order])
    near = np.empty(grid.cell_count, dtype=np.uint8)
    occupied_around(corner_sorter.cell_start, grid.dims, near)
    assert 0 < near.sum() < 0.5 * grid.cell_count and 0 < near[sorter.sorted_cell].sum() < 300
    difference = position.T[:, None, :] - corner.T[None, :, :]
    close = np.einsum("ijk,ijk->ij", difference, difference) < h * h
    found = NeighbourList().find(position, sorter.sorted_cell, grid.dims, corner,
                                 corner_sorter.cell_start, h, near)
    assert 0 < found.count.sum() and np.array_equal(found.count, close.sum(axis=1))
    for i, row in enumerate(close):
        assert set(found.index[i, :found.count[i]]) == set(np.nonzero(row)[0]), i


def test_crowded_cell_rows_longer_than_one_mask_lose_nothing():
    """Particles crowded into a few cells, so that a cell row's candidates fill several 64-bit masks
    and end on a mask's edge, get the brute-force sets among themselves and against other points."""
    rng = np.random.default_rng(11)
    h = 0.1
    clump = rng.uniform(0.12, 0.19, size=(450, 3))
    spread = rng.uniform(0.0, 0.4, size=(150, 3))
    points = np.vstack([clump, spread])
    grid = NeighbourGrid.covering([0, 0, 0], [0.4, 0.4, 0.4], h)
    sorter = CellSorter(grid, len(points))
    position = np.ascontiguousarray(points.T)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    rows = np.diff(sorter.cell_start)
    assert rows.max() > 3 * 64
    expected = brute_force_pairs(points, h)
    assert grid_pairs(points, grid, h) == expected
    found = NeighbourList().find(position, sorter.sorted_cell, grid.dims, position,
                                 sorter.cell_start, h)
    difference = position.T[:, None, :] - position.T[None, :, :]
    close = np.einsum("ijk,ijk->ij", difference, difference) < h * h
    assert np.array_equal(found.count, close.sum(axis=1))
    for i, row in enumerate(close):
        assert list(found.index[i, :found.count[i]]) == list(np.nonzero(row)[0]), i


def test_the_parallel_transpose_writes_the_same_rows_for_any_split():
    """The full rows transposed from the forward ones hold the brute-force sets and are the same,
    slot for slot, for any split into parallel ranges, points off the grid included."""
    rng = np.random.default_rng(11)
    h = 0.1
    lower, upper = np.zeros(3), np.array([1.6, 1.0, 0.8])
    points = np.vstack([rng.uniform(lower, upper, size=(5000, 3)),
                        rng.uniform(lower - 0.2, upper + 0.2, size=(200, 3))])
    grid = NeighbourGrid.covering(lower, upper, h)
    sorter = CellSorter(grid, len(points))
    position = np.ascontiguousarray(points.T)
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    forward = NeighbourList(64)
    forward._reserve(len(points))
    find_forward_neighbours(position, sorter.sorted_cell, grid.dims, sorter.cell_start, h,
                            forward.index, forward.count)
    assert forward.count.max() <= forward.width
    branching = NeighbourList(64)   # the other search `ForwardSearch` may pick: the same rows
    branching._reserve(len(points))
    find_forward_neighbours_branching(position, sorter.sorted_cell, grid.dims, sorter.cell_start,
                                      h, branching.index, branching.count)
    assert np.array_equal(branching.count, forward.count)
    for i in range(len(points)):
        assert np.array_equal(branching.index[i, :branching.count[i]],
                              forward.index[i, :forward.count[i]]), i
    rows = []
    for chunks in (1, 2, 3, 7, 64):
        index = np.full((len(points), 128), -1, dtype=np.int32)
        count = np.zeros(len(points), dtype=np.int32)
        widest = transpose_forward(forward.index, forward.count, sorter.sorted_cell,
                                   sorter.cell_start, grid.dims, chunks, index, count)
        assert widest == count.max() <= index.shape[1]
        rows.append((index, count))
    for index, count in rows[1:]:
        assert np.array_equal(count, rows[0][1]) and np.array_equal(index, rows[0][0])
    index, count = rows[0]
    found = {(int(sorter.order[i]), int(sorter.order[j]))
             for i in range(len(points)) for j in index[i, :count[i]]}
    assert found == brute_force_pairs(points, h)
    # each row ascending: the slots before i, then after
    assert all(np.all(np.diff(index[i, :count[i]]) > 0) for i in range(len(points)))


def test_sort_orders_particles_by_cell():
    """The counting sort orders the particles by cell, permutes them all, and starts each cell's
    slots at its count's prefix sum."""
    rng = np.random.default_rng(7)
    grid = NeighbourGrid.covering([0, 0, 0], [1, 1, 1], 0.1)
    position = np.ascontiguousarray(rng.uniform(0, 1, size=(3, 5000)))
    sorter = CellSorter(grid, 5000)
    sorter.sort(position)
    assert np.all(np.diff(sorter.sorted_cell) >= 0)
    assert sorted(sorter.order.tolist()) == list(range(5000))
    counts = np.bincount(sorter.cell, minlength=grid.cell_count)
    assert np.array_equal(np.diff(sorter.cell_start), counts)


def test_verlet_lists_are_rebuilt_only_after_half_the_skin_and_give_the_same_step():
    """Lists with a skin are rebuilt only after some particle has moved half the skin, and the steps
    they give equal those of lists rebuilt every step."""
    from sph_ros.simulation import Simulation

    overrides = {"solver": "wcsph", "particle_spacing": 0.02}
    with_skin = Simulation.from_scene("tank", {**overrides, "neighbour_skin": 0.3})
    every_step = Simulation.from_scene("tank", {**overrides, "neighbour_skin": 0.0})
    search = with_skin.solver.neighbours
    assert search.skin == pytest.approx(0.3 * search.support)
    assert with_skin.grid.cell_size == pytest.approx(1.3 * every_step.grid.cell_size)
    for _ in range(300):
        with_skin.step()
        every_step.step()
    assert 2 < search.builds < 150
    assert every_step.solver.neighbours.builds == 300
    a, b = with_skin.state, every_step.state
    assert np.allclose(a.position, b.position, rtol=0, atol=1e-9)
    # between builds no particle has moved half the skin from where the lists were built
    from sph_ros.core.grid import max_displacement_squared

    assert max_displacement_squared(with_skin.raw_state.position, search._reference) < (0.5 * search.skin) ** 2


def test_wcsph_keeps_its_lists_for_several_steps_by_default_and_the_others_search_every_step():
    """wcsph's default skin of 0.1 h lasts several of its steps, while dfsph and the seed's model,
    with no skin, search every step."""
    from sph_ros.simulation import Simulation

    for solver, extra in (("wcsph", {}), ("dfsph", {}),
                          ("muller2003", {"time_step": 0.001, "viscosity": 0.002})):
        sim = Simulation.from_scene("tank", {"solver": solver, "particle_spacing": 0.02, **extra})
        for _ in range(40):
            sim.step()
        builds = sim.solver.neighbours.builds
        if solver == "wcsph":
            assert sim.solver.neighbours.skin == pytest.approx(0.1 * sim.solver.neighbours.support)
            assert builds <= 20, builds
        else:
            assert sim.solver.neighbours.skin == 0.0 and builds == 40, (solver, builds)


def test_the_forward_search_keeps_the_faster_of_its_two_variants(monkeypatch):
    """`ForwardSearch` keeps the search with the smaller median time over its first 2 x TRIALS
    builds, whichever of the two is made slower."""
    import time

    rng = np.random.default_rng(5)
    grid = NeighbourGrid.covering(np.zeros(3), np.ones(3), 0.1)
    sorter = CellSorter(grid, 2000)
    position = np.ascontiguousarray(rng.uniform(0.0, 1.0, (3, 2000)))
    sorter.sort(position)
    position = np.ascontiguousarray(position[:, sorter.order])
    index = np.zeros((2000, 64), dtype=np.int32)
    count = np.zeros(2000, dtype=np.int32)
    for slow, expected in (("find_forward_neighbours", 1), ("find_forward_neighbours_branching", 0)):
        original = getattr(grid_module, slow)
        monkeypatch.setattr(grid_module, slow,
                            lambda *a, f=original: time.sleep(0.005) or f(*a))
        search = ForwardSearch()
        for _ in range(2 * ForwardSearch.TRIALS + 2):
            search(position, sorter.sorted_cell, grid.dims, sorter.cell_start, 0.1, index, count)
        assert search.chosen == expected, slow
        monkeypatch.setattr(grid_module, slow, original)
