"""The liquid's surface as a triangle mesh, reconstructed from particle positions with splashsurf
(Löschner et al., its Python bindings `pysplashsurf`), and written as PLY or OBJ.

splashsurf interpolates a "colour field" (the fraction of a volume filled with liquid) with SPH
kernels over the particles and extracts its iso-surface with marching cubes. Its parameters are all
derived from the particle spacing s (every length in metres):

- particle radius: the radius of the sphere of volume s^3, (3 / (4 pi))^(1/3) s, so that the
  reconstructed volume is the particles' volume N s^3;
- smoothing length 2 radii (splashsurf's recommended range is 1.5 to 2.5 radii: shorter gives a
  bumpy surface, longer rounds the corners off);
- marching-cubes cell 0.5 radii (finer cells cost more and do not make it more accurate than the
  particles);
- iso-surface threshold 0.6 (splashsurf's default).

The reconstruction is closed around the liquid (also where the liquid touches the container's
walls), so the mesh's volume is the liquid's.
"""
import math
from pathlib import Path

import numpy as np

SMOOTHING_LENGTH_RADII = 2.0
CUBE_SIZE_RADII = 0.5
ISO_SURFACE_THRESHOLD = 0.6
SURFACE_FORMATS = ("ply", "obj")


def volume_radius(spacing):
    """The radius (m) of the sphere whose volume is a particle's, spacing^3 (spacing in m)."""
    return (3.0 / (4.0 * math.pi)) ** (1.0 / 3.0) * float(spacing)


def reconstruct_surface(positions, spacing, *, radius=None, smoothing_length=None, cube_size=None,
                        iso_threshold=ISO_SURFACE_THRESHOLD, rest_density=1000.0):
    """(vertices (V, 3) float64 m, triangles (T, 3) int64) of the surface of the liquid whose
    particles are at `positions` (N, 3) m (rows with NaN are left out), `spacing` m apart at rest.

    `radius` (m) defaults to `volume_radius(spacing)`, `smoothing_length` (m) to 2 radii and
    `cube_size` (m, the marching-cubes cell) to 0.5 radii; `iso_threshold` is splashsurf's colour
    field level and `rest_density` (kg/m^3) its rest density (it cancels out of the colour field).
    Triangles are wound with outward normals. No particles: empty arrays."""
    import pysplashsurf

    points = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    points = np.ascontiguousarray(points[np.isfinite(points).all(axis=1)])
    if not float(spacing) > 0:
        raise ValueError(f"spacing must be > 0 m, got {spacing!r}")
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    radius = volume_radius(spacing) if radius is None else float(radius)
    smoothing_length = SMOOTHING_LENGTH_RADII * radius if smoothing_length is None \
        else float(smoothing_length)
    cube_size = CUBE_SIZE_RADII * radius if cube_size is None else float(cube_size)
    # pysplashsurf 0.14 takes both lengths in particle radii (its stub says metres); the grid it
    # reports tells which one it used, and a version that takes metres is called again
    options = dict(particle_radius=radius, rest_density=float(rest_density),
                   iso_surface_threshold=float(iso_threshold))
    result = pysplashsurf.reconstruct_surface(points, smoothing_length=smoothing_length / radius,
                                              cube_size=cube_size / radius, **options)
    if not math.isclose(result.grid.cell_size, cube_size, rel_tol=1e-3):
        result = pysplashsurf.reconstruct_surface(points, smoothing_length=smoothing_length,
                                                  cube_size=cube_size, **options)
    mesh = result.mesh
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    return vertices, triangles


def mesh_volume(vertices, triangles):
    """Signed volume (m^3) enclosed by a closed triangle mesh (vertices in m): the sum of the
    tetrahedra from the origin to each triangle; positive when the triangles wind outwards."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    if len(t) == 0:
        return 0.0
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def write_surface(path, vertices, triangles, file_format=None):
    """Write a surface mesh (vertices (V, 3) m, triangles (T, 3) int) to `path` as PLY (binary)
    or OBJ; `file_format` ("ply" or "obj") defaults to the path's suffix. Returns the path.
    ValueError for another format, OSError if the file cannot be written."""
    import trimesh

    path = Path(path)
    file_format = (file_format or path.suffix.lstrip(".")).lower()
    if file_format not in SURFACE_FORMATS:
        raise ValueError(f"surface format {file_format!r}: known formats are "
                         f"{', '.join(SURFACE_FORMATS)}")
    mesh = trimesh.Trimesh(vertices=np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
                           faces=np.asarray(triangles, dtype=np.int64).reshape(-1, 3),
                           process=False)
    data = mesh.export(file_type=file_format)
    with open(path, "wb") as handle:
        handle.write(data if isinstance(data, bytes) else data.encode("utf-8"))
    return path
