"""The cell grid finds exactly the brute-force neighbour sets."""
import numpy as np
import pytest

from sph_ros.core.grid import CellSorter, NeighbourGrid, neighbour_pairs


def brute_force_pairs(points, radius):
    difference = points[:, None, :] - points[None, :, :]
    close = np.einsum("ijk,ijk->ij", difference, difference) < radius * radius
    np.fill_diagonal(close, False)
    return set(zip(*np.nonzero(close)))


def grid_pairs(points, grid, radius):
    sorter = CellSorter(grid, len(points))
    position = np.ascontiguousarray(points.T)
    sorter.sort(position)
    order = sorter.order
    sorted_position = np.ascontiguousarray(position[:, order])
    pairs = neighbour_pairs(sorted_position, sorter.sorted_cell, sorter.cell_start, grid.dims, radius)
    return {(int(order[i]), int(order[j])) for i, j in pairs}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_neighbours_equal_brute_force(seed):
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


def test_sort_orders_particles_by_cell():
    rng = np.random.default_rng(7)
    grid = NeighbourGrid.covering([0, 0, 0], [1, 1, 1], 0.1)
    position = np.ascontiguousarray(rng.uniform(0, 1, size=(3, 5000)))
    sorter = CellSorter(grid, 5000)
    sorter.sort(position)
    assert np.all(np.diff(sorter.sorted_cell) >= 0)
    assert sorted(sorter.order.tolist()) == list(range(5000))
    counts = np.bincount(sorter.cell, minlength=grid.cell_count)
    assert np.array_equal(np.diff(sorter.cell_start), counts)
