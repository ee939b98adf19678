"""Container meshes (the vessel's SOLID material, closed and watertight, container frame, z up, m).

- `box_tank`: an open-top box tank, written out face by face (28 triangles, exact coordinates).
- `closed_box`: the cavity of a box closed by a lid (12 triangles; it encloses the fluid).
- `drinking_glass`: an open-top cylindrical cup, a revolved (r, z) profile.
- `load_mesh`: a mesh file (STL/OBJ/PLY), scaled then translated, checked to be watertight.
"""
from pathlib import Path

import numpy as np
import trimesh


class MeshProblem(ValueError):
    """A mesh file that cannot be used; the builder turns it into a SceneError naming the key."""


def _oriented(vertices, faces):
    """A trimesh mesh with outward normals (positive volume); raises MeshProblem if not closed."""
    mesh = trimesh.Trimesh(vertices=np.asarray(vertices, dtype=np.float64),
                           faces=np.asarray(faces, dtype=np.int64), process=True)
    check_closed(mesh)
    return mesh


def check_closed(mesh):
    """Make the mesh's faces consistently wound with outward normals; MeshProblem if it is not closed."""
    if len(mesh.faces) == 0:
        raise MeshProblem("the mesh has no triangles")
    if not mesh.is_watertight:
        open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise MeshProblem(f"the mesh is not watertight ({open_edges} edges belong to one triangle "
                          "only, or to more than two); a container or fluid mesh must be closed")
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        if not mesh.is_winding_consistent:
            raise MeshProblem("the mesh's triangles cannot be oriented consistently")
    if mesh.volume < 0.0:
        mesh.invert()
    if not mesh.volume > 0.0:
        raise MeshProblem("the mesh encloses no volume")
    return mesh


def box_tank(size, wall_thickness):
    """Open-top box tank: inner cavity x in [-lx/2, lx/2], y in [-ly/2, ly/2], z in [0, lz], walls and
    floor `wall_thickness` thick (outer bottom at z = -wall_thickness, rim at z = lz)."""
    lx, ly, lz = (float(s) for s in size)
    t = float(wall_thickness)
    x, y = 0.5 * lx, 0.5 * ly
    ox, oy = x + t, y + t
    square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
    vertices = (
        [(sx * ox, sy * oy, -t) for sx, sy in square]      # 0-3 outer bottom
        + [(sx * ox, sy * oy, lz) for sx, sy in square]    # 4-7 outer rim
        + [(sx * x, sy * y, lz) for sx, sy in square]      # 8-11 inner rim
        + [(sx * x, sy * y, 0.0) for sx, sy in square]     # 12-15 inner floor
    )
    quads = [(3, 2, 1, 0), (12, 13, 14, 15)]  # outer bottom (facing -z), inner floor (facing +z)
    for a in range(4):
        b = (a + 1) % 4
        quads.append((a, b, 4 + b, 4 + a))            # outer side, facing out
        quads.append((4 + a, 4 + b, 8 + b, 8 + a))    # rim, facing up
        quads.append((8 + a, 8 + b, 12 + b, 12 + a))  # inner side, facing the cavity
    faces = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return _oriented(vertices, faces)


def closed_box(size):
    """The cavity of a closed box: x in [-lx/2, lx/2], y in [-ly/2, ly/2], z in [0, lz]. The mesh
    encloses the fluid (fluid_side inside), so the walls, floor and lid are solid all round."""
    lx, ly, lz = (float(s) for s in size)
    corners = np.array([(sx * 0.5 * lx, sy * 0.5 * ly, z) for z in (0.0, lz)
                        for sx, sy in ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0))])
    quads = [(3, 2, 1, 0), (4, 5, 6, 7)]  # floor facing -z, lid facing +z (out of the cavity)
    for a in range(4):
        b = (a + 1) % 4
        quads.append((a, b, 4 + b, 4 + a))
    faces = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return _oriented(corners, faces)


def fluid_side(container):
    """Which side of the container mesh holds the fluid: 'inside' for a mesh that encloses it and
    for a closed box (its cavity mesh), 'outside' for the vessel's material (open box, glass, mesh)."""
    if container["shape"] == "box":
        return "inside" if container.get("closed") else "outside"
    return container.get("fluid_side", "outside")


def drinking_glass(inner_radius, inner_height, wall_thickness, base_thickness, sections=48):
    """Open-top cylindrical cup: cavity r < inner_radius, z in [0, inner_height]; base z in
    [-base_thickness, 0]; wall from inner_radius to inner_radius + wall_thickness; rim at inner_height.
    `sections` facets around; the polygon's corners lie on the given radii."""
    r, h = float(inner_radius), float(inner_height)
    outer = r + float(wall_thickness)
    b = float(base_thickness)
    profile = np.array([[0.0, -b], [outer, -b], [outer, h], [r, h], [r, 0.0], [0.0, 0.0]])
    mesh = trimesh.creation.revolve(profile, sections=int(sections))
    return _oriented(mesh.vertices, mesh.faces)


def load_mesh(path, scale=1.0, translation=(0.0, 0.0, 0.0)):
    """A closed mesh from an STL/OBJ/PLY file: coordinates * scale + translation."""
    path = Path(path)
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as error:  # trimesh raises many kinds for unreadable files
        raise MeshProblem(f"cannot read the mesh file {path} ({type(error).__name__}: {error})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshProblem(f"cannot read a triangle mesh from {path}")
    vertices = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(scale, dtype=np.float64)
    vertices = vertices + np.asarray(translation, dtype=np.float64)
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.faces, dtype=np.int64), process=True)
    try:
        return check_closed(mesh)
    except MeshProblem as error:
        raise MeshProblem(f"{path.name}: {error}") from None


def container_mesh(container):
    """The container's mesh from its resolved scene mapping (`config['container']`)."""
    shape = container["shape"]
    if shape == "box":
        if container.get("closed"):
            return closed_box(container["size"])
        return box_tank(container["size"], container["wall_thickness"])
    if shape == "glass":
        return drinking_glass(container["inner_radius"], container["inner_height"],
                              container["wall_thickness"], container["base_thickness"],
                              container["sections"])
    if shape == "mesh":
        return load_mesh(container["file"], container["scale"], container["translation"])
    raise ValueError(f"unknown container shape {shape!r}")
