"""Probes, as sloshing experiments place them: the liquid's pressure at a point, and the free
surface's height on a vertical line (scene key `probes`).

- Pressure (Pa) at x_p: the Shepard-normalised kernel average of the particles' pressure,
  p = sum_j p_j W_j / sum_j W_j, W_j = W(|x_p - x_j|) with the scene's support h (Shepard 1968;
  Monaghan 2005, section 6). On a wall the support is half in the wall, so the
  reading is the mean over the wetted half-ball of radius h: the "small area" of the probe is the disc
  of radius h on the wall. A dry probe (no particle within h) reads 0, the ambient pressure.
- Elevation (m) on the line (x_p, y_p): the floor's height plus the liquid's column height. With
  w a 2D kernel of radius h and d_j a particle's horizontal distance to the line, the column height
  is T sum_j w(d_j) / sum_j s(z_j) w(d_j), where s is the floor slab of thickness T (a whole number
  of particle spacings, about 2 h): 1 up to T - a spacing above the floor, 0 from T + a spacing,
  linear between, so that a particle crossing the slab's top moves the reading smoothly and a
  lattice's layers sum to T whatever their offset. The ratio cancels what a wall cuts off the
  footprint and the lattice's sampling of w, so a line by a wall reads as true as one in the middle.
  Where the slab is not full (a dry floor) the column is sum_j V0 w(d_j) / F instead, F the integral
  of w over the container's cross-section there. A column measure rather than the topmost particle's
  height: it resolves the surface below one particle spacing (docs/robot_loop_design.md, "Probes").
"""
from dataclasses import dataclass

import numba as nb
import numpy as np

from .boundary import sample_distance

PRESSURE = "pressure"
ELEVATION = "elevation"
UNITS = {PRESSURE: "Pa", ELEVATION: "m"}
# samples per footprint radius when integrating the 2D weight over the cross-section
_FOOTPRINT_SAMPLES = 24


@dataclass(frozen=True)
class Probe:
    """One probe: `name`, `kind` (PRESSURE or ELEVATION), `point` (3,) m in the container frame (an
    elevation probe's z is its line's floor height), `unit`."""

    name: str
    kind: str
    point: np.ndarray

    @property
    def unit(self):
        return UNITS[self.kind]


@nb.njit(cache=True, nogil=True)
def _phi_at(phi, origin, inverse_cell_size, points, out):
    for k in range(points.shape[0]):
        out[k] = sample_distance(phi, origin, inverse_cell_size, points[k, 0], points[k, 1],
                                 points[k, 2])[0]


def _phi(field, points):
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty(points.shape[0])
    _phi_at(field.phi, field.origin, 1.0 / field.cell_size, points, out)
    return out


def _in_grid(field, point):
    upper = field.origin + (np.array(field.phi.shape) - 1) * field.cell_size
    return bool(np.all(point >= field.origin) and np.all(point <= upper))


def _weight_2d(distance, radius):
    """(1 - q^2)^3 for q = d / radius < 1, normalised to integrate to 1 over the plane."""
    q2 = np.minimum((distance / radius) ** 2, 1.0)
    return 4.0 / (np.pi * radius * radius) * (1.0 - q2) ** 3


class ProbeSet:
    """The scene's probes over its distance field: `values(state)` -> {name: value}."""

    def __init__(self, specs, distance_field, support, particle_mass, rest_density, spacing):
        self.field = distance_field
        self.support = float(support)
        self.spacing = float(spacing)
        self.slab = max(1, round(2.0 * support / spacing)) * self.spacing
        self.particle_mass = float(particle_mass)
        self.rest_density = float(rest_density)
        self.probes = []
        self._footprint = {}
        for spec in specs:
            kind = PRESSURE if PRESSURE in spec else ELEVATION
            if kind == PRESSURE:
                point = np.array(spec[PRESSURE], dtype=np.float64)
            else:
                point = self._floor_point(spec["name"], spec[ELEVATION])
            if not _in_grid(distance_field, point):
                raise ValueError(f"scene key 'probes': probe {spec['name']!r} at {point.tolist()} m "
                                 "is outside the container's grid")
            self.probes.append(Probe(spec["name"], kind, point))
            if kind == ELEVATION:
                self._footprint[spec["name"]] = self._cross_section_integral(point)

    def _floor_point(self, name, xy):
        """(x, y, z_floor): the lowest point of the line inside the container (phi > 0 and inside
        the vessel), found on the distance field's nodes and refined to phi = 0 by bisection."""
        field = self.field
        heights = field.origin[2] + np.arange(field.phi.shape[2]) * field.cell_size
        line = np.column_stack([np.full_like(heights, xy[0]), np.full_like(heights, xy[1]), heights])
        phi = _phi(field, line)
        i, j = (int(round((c - o) / field.cell_size)) for c, o in zip(xy, field.origin[:2]))
        inside = np.zeros(len(heights), dtype=bool)
        if 0 <= i < field.phi.shape[0] and 0 <= j < field.phi.shape[1]:
            inside = (field.inside[i, j, :] != 0) & (phi > 0.0)
        wet = np.nonzero(inside)[0]
        if not len(wet):
            raise ValueError(f"scene key 'probes': elevation probe {name!r}'s line at {list(xy)} m "
                             "does not pass through the container's interior")
        k = wet[0]
        solid = np.nonzero(phi[:k] < 0.0)[0]
        if not len(solid):  # no wall node below: the grid's own bottom
            return line[k]
        lo, hi = heights[solid[-1]], heights[k]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _phi(field, [xy[0], xy[1], mid])[0] > 0.0:
                hi = mid
            else:
                lo = mid
        return np.array([xy[0], xy[1], hi])

    def _cross_section_integral(self, floor):
        """F: the 2D weight integrated over the part of the footprint disc inside the container,
        sampled one support above the floor (the cross-section where the liquid is)."""
        h = self.support
        step = h / _FOOTPRINT_SAMPLES
        offsets = np.arange(-_FOOTPRINT_SAMPLES, _FOOTPRINT_SAMPLES + 1) * step
        dx, dy = np.meshgrid(offsets, offsets, indexing="ij")
        distance = np.hypot(dx, dy).ravel()
        points = np.column_stack([floor[0] + dx.ravel(), floor[1] + dy.ravel(),
                                  np.full(distance.size, floor[2] + h)])
        wet = _phi(self.field, points) > 0.0
        return float(np.sum(_weight_2d(distance[wet], h)) * step * step)

    def values(self, position, pressure):
        """{name: value} for particles at `position` (3, N) m with `pressure` (N,) Pa: pressure
        probes in Pa, elevation probes as the surface's height z in m."""
        out = {}
        h = self.support
        for probe in self.probes:
            if probe.kind == PRESSURE:
                offset = position - probe.point[:, None]
                r = np.sqrt(np.einsum("ij,ij->j", offset, offset))
                near = r < h
                if not near.any():
                    out[probe.name] = 0.0
                    continue
                q = r[near] / h
                # Wendland C2; the particles' volumes m / rho_j are taken as equal, as they are to
                # the compression's fraction, so that the reading needs no density
                weight = (1.0 - q) ** 4 * (1.0 + 4.0 * q)
                out[probe.name] = float(np.sum(weight * pressure[near]) / np.sum(weight))
            else:
                d = np.hypot(position[0] - probe.point[0], position[1] - probe.point[1])
                near = d < h
                weight = _weight_2d(d[near], h)
                total = float(np.sum(weight))
                above = position[2, near] - probe.point[2]
                taper = np.clip((self.slab + self.spacing - above) / (2.0 * self.spacing), 0.0, 1.0)
                slab = float(np.sum(weight * taper))
                volume = self.particle_mass / self.rest_density
                footprint = self._footprint[probe.name]
                # a full slab holds footprint * slab / volume of the weight
                if slab * volume >= 0.5 * footprint * self.slab:
                    column = self.slab * total / slab
                else:
                    column = volume * total / footprint
                out[probe.name] = float(probe.point[2] + column)
        return out
