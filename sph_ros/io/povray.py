"""POV-Ray 3.7 scenes of the liquid in its container, and their rendering with the `povray` program.

A scene (`povray_scene`) holds the container mesh as a `mesh2` of glass (transparent, ior 1.5) and
the liquid as a `blob` of one sphere per particle (the seed's rendering: "spheres covered with goo
which stretches to smoothly join them") with a water interior (ior 1.33, a slight blue fade), lit
and framed from the container's bounds. The camera is placed as matplotlib's 3D view
(`elevation`/`azimuth` in degrees), so a preview (`sph_ros.io.render`) and a POV-Ray frame of the
same frame show the same side.

Coordinates: the simulation's container frame is right-handed with z up; POV-Ray's is left-handed
with y up. Every vector is written as <x, z, y>: swapping two axes flips the handedness, so the
picture is not mirrored and y is up.

`render_povray` runs `povray` on many scenes at once (one process per scene, `jobs` at a time) and
writes each PNG next to its scene; `PovrayNotFound` when the program is missing, `PovrayError` with
the tail of its output when it fails.
"""
import math
import os
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

# Blob spheres of radius 1.75 spacings and strength 1: this threshold puts the surface of a resting
# lattice half a spacing beyond its outer particles, so the blob holds the particles' volume
# (N s^3); the derivation and the cost of other radii are in docs/render_design.md.
BLOB_RADIUS_FACTOR = 1.75
BLOB_THRESHOLD = 2.55
DEFAULT_ELEVATION = 25.0
DEFAULT_AZIMUTH = -60.0
DEFAULT_SIZE = (640, 480)
CAMERA_ANGLE = 35.0            # horizontal field of view, degrees
FRAME_MARGIN = 1.08            # the container's bounding sphere fills the view with this margin
POVRAY = "povray"
OUTPUT_TAIL_LINES = 12


class PovrayError(RuntimeError):
    """`povray` failed on a scene; the message names the scene, the exit status and the tail of
    povray's output."""


class PovrayNotFound(PovrayError):
    """The `povray` program is not on PATH."""


def _vec(p):
    """A container-frame point (x, y, z) in m as a POV-Ray vector <x, z, y> (module docstring)."""
    return f"<{p[0]:.6g},{p[2]:.6g},{p[1]:.6g}>"


def eye_direction(elevation, azimuth):
    """Unit vector from the scene towards the camera (container frame) for a view at `elevation`
    and `azimuth` degrees, as matplotlib's 3D axes define them."""
    e, a = math.radians(elevation), math.radians(azimuth)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def camera_for_bounds(lower, upper, elevation=DEFAULT_ELEVATION, azimuth=DEFAULT_AZIMUTH,
                      width=DEFAULT_SIZE[0], height=DEFAULT_SIZE[1], angle=CAMERA_ANGLE):
    """(location, look_at) in m, container frame, of a perspective camera with a horizontal field
    of view `angle` degrees and the image aspect `width`/`height` that sees the whole box
    `lower`..`upper` (m) from the direction of `elevation`/`azimuth` degrees."""
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    centre = 0.5 * (lower + upper)
    radius = 0.5 * float(np.linalg.norm(upper - lower))
    half_h = math.radians(angle) / 2.0
    half_v = math.atan(math.tan(half_h) * height / width)
    distance = FRAME_MARGIN * radius / math.sin(min(half_h, half_v))
    return centre + distance * eye_direction(elevation, azimuth), centre


def _mesh2(vertices, faces):
    """The `mesh2` text of a triangle mesh (vertices (V, 3) m, faces (F, 3) int), no material."""
    lines = ["mesh2 {", f"  vertex_vectors {{ {len(vertices)},"]
    lines.append(",\n".join("    " + _vec(v) for v in vertices))
    lines.append("  }")
    lines.append(f"  face_indices {{ {len(faces)},")
    lines.append(",\n".join(f"    <{int(f[0])},{int(f[1])},{int(f[2])}>" for f in faces))
    lines.append("  }")
    return lines


def povray_scene(positions, mesh_vertices, mesh_faces, particle_spacing, *,
                 width=DEFAULT_SIZE[0], height=DEFAULT_SIZE[1], elevation=DEFAULT_ELEVATION,
                 azimuth=DEFAULT_AZIMUTH, sim_time=None, floor=True, closed=True):
    """The text of a POV-Ray 3.7 scene of one frame.

    `positions` (N, 3) m: the particles (rows with NaN are left out); `mesh_vertices` (V, 3) m and
    `mesh_faces` (F, 3) int: the container, in the same frame; `particle_spacing` (m) sets the
    blob spheres' radius. The camera sees the container's bounds from `elevation`/`azimuth`
    degrees at the aspect of `width` x `height` pixels; `floor` adds a checkered floor under the
    container (it shows the glass's refraction); `closed` declares the container mesh watertight
    (its inside then is glass, as refraction needs); `sim_time` (s) is written as a comment."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    positions = positions[np.isfinite(positions).all(axis=1)]
    vertices = np.asarray(mesh_vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(mesh_faces, dtype=np.int64).reshape(-1, 3)
    spacing = float(particle_spacing)
    if not spacing > 0:
        raise ValueError(f"particle_spacing must be > 0 m, got {particle_spacing!r}")
    bounded = vertices if len(vertices) else positions
    if len(bounded) == 0:
        lower, upper = -np.full(3, spacing), np.full(3, spacing)
    else:
        lower, upper = bounded.min(axis=0), bounded.max(axis=0)
    size = float(np.linalg.norm(upper - lower)) or spacing
    location, look_at = camera_for_bounds(lower, upper, elevation, azimuth, width, height)
    eye = eye_direction(elevation, azimuth)
    # key light above and to the left of the camera, a weaker shadowless fill from the camera
    key = look_at + 3.0 * size * eye_direction(min(elevation + 35.0, 80.0), azimuth + 40.0)
    fill = location + 0.2 * size * eye
    lines = ["// sph_ros: the liquid of one frame (container frame, written <x, z, y>, metres)"]
    if sim_time is not None:
        lines.append(f"// simulated time {float(sim_time):.6f} s, {len(positions)} particles")
    lines += [
        "#version 3.7;",
        "global_settings { assumed_gamma 1.0 max_trace_level 10 ambient_light rgb <1,1,1> }",
        "background { color rgb <0.93, 0.95, 0.98> }",
        "camera {",
        "  perspective",
        f"  location {_vec(location)}",
        "  sky <0, 1, 0>",
        "  up <0, 1, 0>",
        f"  right <{width / height:.6g}, 0, 0>",
        f"  angle {CAMERA_ANGLE:g}",
        f"  look_at {_vec(look_at)}",
        "}",
        f"light_source {{ {_vec(key)} color rgb <1, 1, 1> }}",
        f"light_source {{ {_vec(fill)} color rgb <0.35, 0.35, 0.35> shadowless }}",
    ]
    if floor:
        # just under the container, so that its base does not coincide with the floor
        lines += [
            f"plane {{ <0, 1, 0>, {lower[2] - 1e-3 * size:.6g}",
            f"  pigment {{ checker color rgb <0.80, 0.80, 0.82> color rgb <0.55, 0.57, 0.60> "
            f"scale {size / 10.0:.6g} }}",
            "  finish { ambient 0.15 diffuse 0.8 }",
            "}",
        ]
    if len(faces):
        lines += _mesh2(vertices, faces)
        if closed:
            lines.append("  inside_vector <0, 1, 0>")
        lines += [
            "  material {",
            "    texture {",
            "      pigment { rgbf <0.97, 0.99, 1.0, 0.96> }",
            "      finish { ambient 0 diffuse 0.03 specular 0.6 roughness 0.002 "
            "reflection { 0.02, 0.2 fresnel on } conserve_energy }",
            "    }",
            "    interior { ior 1.5 }",
            "  }",
            # a glass wall's shadow darkens little and is dear to trace (docs/render_design.md)
            "  no_shadow",
            "}",
        ]
    if len(positions):
        radius = BLOB_RADIUS_FACTOR * spacing
        # the fade colour is reached through a depth of the order of the container's size
        fade = 0.5 * float(np.min(upper - lower)) if len(vertices) else 10.0 * spacing
        lines.append("blob {")
        lines.append(f"  threshold {BLOB_THRESHOLD:g}")
        lines.append("\n".join(f"  sphere {{ {_vec(p)}, {radius:.6g}, 1 }}" for p in positions))
        lines += [
            "  material {",
            "    texture {",
            "      pigment { rgbf <0.90, 0.96, 1.0, 0.92> }",
            "      finish { ambient 0 diffuse 0.05 specular 0.8 roughness 0.001 "
            "reflection { 0.02, 0.3 fresnel on } conserve_energy }",
            "    }",
            f"    interior {{ ior 1.33 fade_distance {fade:.6g} fade_power 1001 "
            "fade_color <0.30, 0.62, 0.88> }",
            "  }",
            "  no_shadow",
            "}",
        ]
    return "\n".join(lines) + "\n"


def write_povray_scene(path, positions, mesh_vertices, mesh_faces, particle_spacing, **options):
    """Write `povray_scene(positions, mesh_vertices, mesh_faces, particle_spacing, **options)` to
    `path` (a .pov file; its folder must exist); returns the path. OSError if it cannot be
    written."""
    text = povray_scene(positions, mesh_vertices, mesh_faces, particle_spacing, **options)
    path = Path(path)
    temporary = path.with_name(path.name + ".tmp")
    # written whole, then renamed: a reader (or a parallel povray) never sees half a scene
    with open(temporary, "w", encoding="ascii") as handle:
        handle.write(text)
    os.replace(temporary, path)
    return path


def povray_program():
    """The path of `povray` on PATH; PovrayNotFound if there is none."""
    found = shutil.which(POVRAY)
    if found is None:
        raise PovrayNotFound("povray not found: install the Debian package povray "
                             "(apt-get install povray)")
    return found


def _render_one(program, pov, width, height, quality, antialias, threads):
    pov = Path(pov).resolve()
    png = pov.with_suffix(".png")
    argv = [program, f"+I{pov.name}", f"+O{png.name}", f"+W{int(width)}", f"+H{int(height)}",
            "+FN", "-D", "-V", "-P", f"+Q{int(quality)}", f"+WT{int(threads)}"]
    argv.append("+A0.3" if antialias else "-A")
    # run in the scene's folder: POV-Ray's default file-I/O security allows writing there
    result = subprocess.run(argv, cwd=pov.parent, stdin=subprocess.DEVNULL,
                            capture_output=True, text=True, errors="replace")
    if result.returncode != 0 or not png.is_file():
        output = (result.stderr or "") + (result.stdout or "")
        tail = " | ".join(line.strip() for line in output.strip().splitlines()[-OUTPUT_TAIL_LINES:]
                          if line.strip())
        raise PovrayError(f"povray failed on {pov} (exit status {result.returncode}): "
                          f"{tail or 'no output'}")
    return png


def render_povray(pov_paths, width=DEFAULT_SIZE[0], height=DEFAULT_SIZE[1], jobs=None,
                  quality=9, antialias=False):
    """Render the POV-Ray scenes `pov_paths` to PNGs of `width` x `height` pixels, each written
    next to its scene (`frame_00000.pov` -> `frame_00000.png`), `jobs` povray processes at a time
    (default: one per CPU core), each on its share of the cores. Returns the PNG paths in the
    order of `pov_paths`. `quality` is povray's +Q (8 or more traces refraction); `antialias`
supersamples edges (+A0.3), at several times the cost. PovrayNotFound
    when povray is not on PATH; PovrayError (naming the scene, with povray's output) when a
    render fails."""
    program = povray_program()
    paths = [Path(p) for p in pov_paths]
    cores = os.cpu_count() or 1
    jobs = max(1, min(int(jobs or cores), len(paths) or 1))
    threads = max(1, cores // jobs)
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(_render_one, program, p, width, height, quality, antialias,
                               threads) for p in paths]
        try:
            return [future.result() for future in futures]
        except BaseException:
            # the first failure ends the batch: scenes not yet started are not rendered
            for future in futures:
                future.cancel()
            raise
