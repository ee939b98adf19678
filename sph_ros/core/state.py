"""Particle state as contiguous structure-of-arrays: vectors (3, N), scalars (N,), SI units."""
import numba as nb
import numpy as np

from .grid import CellSorter, gather, gather_columns


class ParticleState:
    """position (m), velocity (m/s), acceleration (internal force per mass, m/s^2), density (kg/m^3),
    pressure (Pa), and particle_id: the index each particle had at the start, since the arrays are
    kept sorted by grid cell."""

    def __init__(self, position, velocity, grid):
        position = np.asarray(position, dtype=np.float64)
        n = position.shape[0]
        self.position = np.ascontiguousarray(position.T)
        self.velocity = np.ascontiguousarray(np.asarray(velocity, dtype=np.float64).T)
        self.acceleration = np.zeros((3, n))
        self.density = np.zeros(n)
        self.pressure = np.zeros(n)
        self.particle_id = np.arange(n, dtype=np.int64)
        self.sorter = CellSorter(grid, n)
        self._vector_scratch = np.empty((3, n))
        self._id_scratch = np.empty(n, dtype=np.int64)
        self._scalar_scratch = np.empty(n)
        self._carried = []

    def carry(self, name, value=0.0):
        """Add a per-particle float array `name` (N,) that a solver keeps from step to step (it is
        reordered with the particles by `sort_by_cell` and thinned by `remove`), filled with
        `value`; one already carried keeps its values. Returns it."""
        if name in self._carried:
            return getattr(self, name)
        array = np.full(self.count, value, dtype=np.float64)
        setattr(self, name, array)
        self._carried.append(name)
        return array

    def remove(self, gone):
        """Drop the particles where the bool mask `gone` (N,) is set, keeping the others' order,
        values and particle_id (so ids then have gaps)."""
        keep = ~np.asarray(gone, dtype=np.bool_)
        for name in ("position", "velocity", "acceleration"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[:, keep]))
        for name in ("density", "pressure", "particle_id", *self._carried):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[keep]))
        n = self.count
        self.sorter = CellSorter(self.sorter.grid, n)
        self._vector_scratch = np.empty((3, n))
        self._id_scratch = np.empty(n, dtype=np.int64)
        self._scalar_scratch = np.empty(n)

    def arrays(self):
        """Copies of every per-particle array (the carried ones included), by name: what
        `from_arrays` rebuilds the state from."""
        names = ("position", "velocity", "acceleration", "density", "pressure", "particle_id",
                 *self._carried)
        return {name: getattr(self, name).copy() for name in names}

    @classmethod
    def from_arrays(cls, arrays, grid):
        """A new state holding copies of `arrays` (as `arrays` gives them: (3, N) vectors in the
        stored order), sorted later on `grid` like any state; names beyond the fixed ones are
        carried."""
        position = np.asarray(arrays["position"])
        state = cls(np.zeros((position.shape[1], 3)), np.zeros((position.shape[1], 3)), grid)
        for name, value in arrays.items():
            if name not in ("position", "velocity", "acceleration", "density", "pressure",
                            "particle_id"):
                state.carry(name)
            setattr(state, name, np.array(value, copy=True, order="C"))
        return state

    @property
    def count(self):
        return self.position.shape[1]

    def sort_by_cell(self):
        """Reorder position, velocity and particle_id by grid cell (stable, deterministic)."""
        self.sorter.sort(self.position)
        order = self.sorter.order
        for name in ("position", "velocity"):
            gather_columns(getattr(self, name), order, self._vector_scratch)
            self._vector_scratch, swapped = getattr(self, name), self._vector_scratch
            setattr(self, name, swapped)
        gather(self.particle_id, order, self._id_scratch)
        self.particle_id, self._id_scratch = self._id_scratch, self.particle_id
        for name in self._carried:
            gather(getattr(self, name), order, self._scalar_scratch)
            self._scalar_scratch, swapped = getattr(self, name), self._scalar_scratch
            setattr(self, name, swapped)

    def in_id_order(self):
        """Copies of the per-particle arrays ordered by particle_id: position/velocity (N, 3)."""
        n = self.count
        out = {"position": np.empty((n, 3)), "velocity": np.empty((n, 3)), "density": np.empty(n),
               "pressure": np.empty(n)}
        _in_id_order(self.particle_id, self.position, self.velocity, self.density, self.pressure,
                     out["position"], out["velocity"], out["density"], out["pressure"])
        return out


@nb.njit(cache=True, nogil=True)
def _in_id_order(particle_id, position, velocity, density, pressure, position_out, velocity_out,
                 density_out, pressure_out):
    """`in_id_order`'s copies, sorted by (unique) id through a slot per id: O(N), where a
    comparison sort costs O(N log N) (figures: docs/core_design.md, "state._in_id_order")."""
    n = particle_id.shape[0]
    if n == 0:
        return
    slot = np.full(particle_id.max() + 1, -1, dtype=np.int64)
    for k in range(n):
        slot[particle_id[k]] = k
    row = 0
    for k in slot:
        if k >= 0:
            for c in range(3):
                position_out[row, c] = position[c, k]
                velocity_out[row, c] = velocity[c, k]
            density_out[row] = density[k]
            pressure_out[row] = pressure[k]
            row += 1
