"""Writes l_tank.stl beside this file: an open-top tank whose cavity is L-shaped in plan view.

    .venv/bin/python config/meshes/make_l_tank.py

Cavity (container frame, z up, m): [-0.125, 0.125] x [-0.125, 0] joined with [-0.125, 0] x [-0.125,
0.125], inner floor at z = 0, inner height 0.125; walls and floor 1/64 m thick. The mesh is the
vessel's material (scene key container.fluid_side: outside), written face by face (no booleans, which
add vertices), every coordinate a multiple of 1/64 m and so exact in the STL's float32.
"""
from pathlib import Path

import numpy as np
import trimesh

U = 1.0 / 64.0
WALL = 1 * U
HEIGHT = 8 * U
# plan outlines, counter-clockwise, vertex n of one facing vertex n of the other
INNER = [(-8, -8), (8, -8), (8, 0), (0, 0), (0, 8), (-8, 8)]
OUTER = [(-9, -9), (9, -9), (9, 1), (1, 1), (1, 9), (-9, 9)]
# both outlines triangulated as a fan from the reflex corner (index 3), which sees every other corner
FAN = [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)]


def l_tank():
    n = len(INNER)
    vertices = ([(x * U, y * U, -WALL) for x, y in OUTER]      # 0..n-1 outer bottom
                + [(x * U, y * U, HEIGHT) for x, y in OUTER]   # n..2n-1 outer rim
                + [(x * U, y * U, HEIGHT) for x, y in INNER]   # 2n..3n-1 inner rim
                + [(x * U, y * U, 0.0) for x, y in INNER])     # 3n..4n-1 inner floor
    faces = [(c, b, a) for a, b, c in FAN]                     # outer bottom, facing -z
    faces += [(3 * n + a, 3 * n + b, 3 * n + c) for a, b, c in FAN]  # inner floor, facing +z
    for a in range(n):
        b = (a + 1) % n
        for quad in ((a, b, n + b, n + a),                     # outer side, facing out
                     (n + a, n + b, 2 * n + b, 2 * n + a),     # rim, facing up
                     (2 * n + a, 2 * n + b, 3 * n + b, 3 * n + a)):  # inner side, facing the cavity
            p, q, r, s = quad
            faces += [(p, q, r), (p, r, s)]
    tank = trimesh.Trimesh(np.array(vertices), np.array(faces), process=True)
    assert tank.is_watertight and tank.is_winding_consistent and tank.volume > 0
    return tank


if __name__ == "__main__":
    path = Path(__file__).with_name("l_tank.stl")
    l_tank().export(str(path))
    print(f"wrote {path}")
