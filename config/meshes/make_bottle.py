"""Writes bottle.stl beside this file: the cavity of a closed bottle, a revolved (r, z) profile.

    .venv/bin/python config/meshes/make_bottle.py

The mesh encloses the fluid (scene key container.fluid_side: inside): a cylindrical body of radius
4 cm from the floor at z = 0 to z = 12 cm, a conical shoulder to a neck of radius 2 cm at z = 16 cm
and the neck up to its closed top at z = 20 cm (container frame, z up, m), 48 facets around. The
shoulder meets the neck at a re-entrant edge, so the cavity is not convex: liquid thrown into the
neck is held by the shoulder on the way back. The neck is two particle spacings wide at 1 cm, so
that coarse runs still carry liquid through it.
"""
from pathlib import Path

import numpy as np
import trimesh

BODY_RADIUS = 0.04
BODY_HEIGHT = 0.12
NECK_RADIUS = 0.02
SHOULDER_TOP = 0.16
NECK_TOP = 0.20
SECTIONS = 48


def bottle():
    profile = np.array([[0.0, 0.0], [BODY_RADIUS, 0.0], [BODY_RADIUS, BODY_HEIGHT],
                        [NECK_RADIUS, SHOULDER_TOP], [NECK_RADIUS, NECK_TOP], [0.0, NECK_TOP]])
    mesh = trimesh.creation.revolve(profile, sections=SECTIONS)
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    return mesh


if __name__ == "__main__":
    path = Path(__file__).with_name("bottle.stl")
    bottle().export(str(path))
    print(f"wrote {path}")
