"""`render`: pictures, POV-Ray scenes and surface meshes of a recorded run's frames.

    render BAG --out DIR [--field speed|pressure|density|height] [--camera ELEV AZIM]
           [--every N] [--start S] [--end S] [--size WxH] [--range LO HI] [--gif] [--fps F]
    render --povray BAG --out DIR [--png] [--jobs N] [--antialias] [--camera ELEV AZIM]
           [--size WxH] [--every N] [--start S] [--end S]
    render --surface BAG --out DIR [--format ply|obj] [--every N] [--start S] [--end S]

The first form draws each frame with matplotlib (`sph_ros.io.render`): DIR/frame_00000.png, ...,
with --gif also DIR/animation.gif (at --fps, by default the bag's own pace in simulated time). The
second writes one POV-Ray 3.7 scene per frame (`sph_ros.io.povray`): DIR/frame_00000.pov, ...;
with --png povray renders them, --jobs at a time, to DIR/frame_00000.png, .... The third writes the
liquid's surface reconstructed by splashsurf (`sph_ros.io.surface`) per frame: DIR/frame_00000.ply
(or .obj). Every form also writes DIR/frames.csv (frame, simulated time in s, particles) and prints
the frames written and their rate.

The container comes from the bag's `container` marker, the particle spacing from its scene.
Bad input (no such bag, an unknown field, an out folder that cannot be written, povray missing)
gives one error line naming the path or option and what is allowed, and exit status 2; a povray
that fails on a scene, exit status 1.
"""
import argparse
import os
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

PROG = "render"
DEFAULT_PREVIEW_SIZE = (800, 600)
DEFAULT_POVRAY_SIZE = (640, 480)
MAX_GIF_FPS = 50.0
EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (`render: error: ...`), exit status 2."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _size(text):
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match or int(match.group(1)) < 16 or int(match.group(2)) < 16:
        raise argparse.ArgumentTypeError(f"{text!r}: expected WIDTHxHEIGHT in pixels, each at "
                                         "least 16 (e.g. 800x600)")
    return int(match.group(1)), int(match.group(2))


def _number(convert, accept, expected):
    """An argparse type: `convert` the text, keep it where `accept(value)`, else say `expected`."""
    def parse(text):
        try:
            value = convert(text)
        except ValueError:
            value = None
        if value is None or not accept(value):
            raise argparse.ArgumentTypeError(f"{text!r}: expected {expected}")
        return value
    return parse


_positive_int = _number(int, lambda v: v >= 1, "a whole number >= 1")
_seconds = _number(float, lambda v: v >= 0, "simulated seconds >= 0")
_positive_float = _number(float, lambda v: v > 0, "a number > 0")


def _finite_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return value


def parse_arguments(argv):
    from ..io.render import DEFAULT_FIELD, FIELDS
    from ..io.surface import SURFACE_FORMATS

    parser = _Parser(prog=PROG, description="Pictures (matplotlib), POV-Ray scenes or surface "
                     "meshes of a recorded run's particle frames.")
    parser.add_argument("bag", metavar="BAG", help="a bag directory (or .mcap file)")
    parser.add_argument("--out", metavar="DIR", required=True,
                        help="folder for the frames (created if missing)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--povray", action="store_true",
                      help="write POV-Ray 3.7 scenes (frame_NNNNN.pov) instead of pictures")
    mode.add_argument("--surface", action="store_true",
                      help="write the liquid's reconstructed surface per frame (PLY or OBJ)")
    parser.add_argument("--field", choices=tuple(FIELDS), default=None,
                        help=f"what colours the particles (default {DEFAULT_FIELD})")
    parser.add_argument("--camera", nargs=2, type=_finite_float, metavar=("ELEV", "AZIM"),
                        default=None, help="view elevation and azimuth in degrees "
                        "(default 25 -60, matplotlib's angles)")
    parser.add_argument("--every", type=_positive_int, default=1, metavar="N",
                        help="every N-th frame of the bag (default 1: all)")
    parser.add_argument("--start", type=_seconds, default=None, metavar="S",
                        help="first simulated second (inclusive)")
    parser.add_argument("--end", type=_seconds, default=None, metavar="S",
                        help="last simulated second (inclusive)")
    parser.add_argument("--size", type=_size, default=None, metavar="WxH",
                        help="image size in pixels (default 800x600; 640x480 with --povray)")
    parser.add_argument("--range", nargs=2, type=_finite_float, default=None,
                        metavar=("LO", "HI"), help="colour range of the field in its SI unit "
                        "(default: 0.5th to 99.5th percentile over the frames rendered)")
    parser.add_argument("--gif", action="store_true", help="also write DIR/animation.gif")
    parser.add_argument("--fps", type=_positive_float, default=None, metavar="F",
                        help="frames per second of the GIF (default: the bag's pace in simulated "
                        f"time, at most {MAX_GIF_FPS:g})")
    parser.add_argument("--png", action="store_true",
                        help="with --povray: render the scenes to PNG with povray")
    parser.add_argument("--jobs", type=_positive_int, default=None, metavar="N",
                        help="with --povray --png: povray processes at a time (default: cores)")
    parser.add_argument("--antialias", action="store_true",
                        help="with --povray --png: antialiased edges (several times slower)")
    parser.add_argument("--format", choices=SURFACE_FORMATS, default=None,
                        help="with --surface: the mesh file format (default ply)")
    arguments = parser.parse_args(argv)

    preview_only = [("--field", arguments.field is not None), ("--range", arguments.range),
                    ("--gif", arguments.gif), ("--fps", arguments.fps is not None)]
    povray_only = [("--png", arguments.png), ("--jobs", arguments.jobs is not None),
                   ("--antialias", arguments.antialias)]
    surface_only = [("--format", arguments.format is not None)]
    if arguments.povray:
        wrong = preview_only + surface_only
    elif arguments.surface:
        wrong = preview_only + povray_only + [("--camera", arguments.camera is not None),
                                              ("--size", arguments.size is not None)]
    else:
        wrong = povray_only + surface_only
    used = [name for name, given in wrong if given]
    if used:
        form = "--povray" if arguments.povray else "--surface" if arguments.surface else \
            "pictures (no --povray or --surface)"
        parser.error(f"argument {used[0]}: not an option of {form}")
    if arguments.fps is not None and not arguments.gif:
        parser.error("argument --fps: only with --gif")
    if arguments.jobs is not None and not arguments.png:
        parser.error("argument --jobs: only with --png")
    if arguments.start is not None and arguments.end is not None \
            and arguments.end < arguments.start:
        parser.error(f"argument --end: {arguments.end:g} s is before --start "
                     f"{arguments.start:g} s")
    if arguments.range is not None and not arguments.range[1] > arguments.range[0]:
        parser.error(f"argument --range: HI {arguments.range[1]:g} must be above LO "
                     f"{arguments.range[0]:g}")
    arguments.field = arguments.field or DEFAULT_FIELD
    arguments.format = arguments.format or "ply"
    return arguments


class _BadInput(Exception):
    """Input the user can correct: the message is the error line."""


def _out_dir(path):
    """The output folder, created and checked writable; _BadInput naming it otherwise."""
    folder = Path(path).expanduser()
    if folder.exists() and not folder.is_dir():
        raise _BadInput(f"--out {folder}: exists and is not a folder; give a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".render_check_"):
            pass
    except OSError as error:
        raise _BadInput(f"--out {folder}: cannot write there ({error.strerror or error}); "
                        "give a folder you can write") from None
    return folder


def _load(arguments):
    from ..io.bag import BagDamageWarning, BagError
    from ..io.render import RenderError, read_render_input

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            content = read_render_input(arguments.bag, start=arguments.start, end=arguments.end)
        except (BagError, RenderError) as error:
            message = str(error)
            # the bag's own errors begin with its path
            raise _BadInput(f"BAG {message}" if message.startswith(str(arguments.bag))
                            else f"BAG {arguments.bag}: {message}") from None
    for warning in caught:
        if not issubclass(warning.category, BagDamageWarning):
            continue      # other libraries' deprecation notes are not the user's business
        print(f"{PROG}: note: {warning.message}", file=sys.stderr, flush=True)
    return content


def _write_index(folder, content, indexes):
    frames = content.frames
    lines = ["frame,sim_time_s,particles"]
    lines += [f"{k},{frames.sim_time[i]:.9f},{int(frames.count[i])}"
              for k, i in enumerate(indexes)]
    (folder / "frames.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


def _gif_fps(content, indexes, every):
    times = content.frames.sim_time[indexes]
    if len(times) < 2:
        return 10.0
    step = float(np.median(np.diff(times)))
    return float(min(MAX_GIF_FPS, max(1.0, 1.0 / step))) if step > 0 else 10.0


def _pictures(arguments, content, folder, indexes):
    import imageio.v3 as iio

    from ..io.povray import DEFAULT_AZIMUTH, DEFAULT_ELEVATION
    from ..io.render import FrameRenderer, field_values, value_range

    frames = content.frames
    elevation, azimuth = arguments.camera or (DEFAULT_ELEVATION, DEFAULT_AZIMUTH)
    if arguments.range is not None:
        limits = tuple(arguments.range)
    else:
        limits = value_range(frames.data[indexes], arguments.field)
    lower, upper = content.bounds()
    renderer = FrameRenderer(lower, upper, field=arguments.field, value_range=limits,
                             elevation=elevation, azimuth=azimuth,
                             size=arguments.size or DEFAULT_PREVIEW_SIZE, spacing=content.spacing)
    gif_frames = [] if arguments.gif else None
    container = None
    started = time.perf_counter()
    for k, index in enumerate(indexes):
        mesh = content.container(index)
        if container is None or mesh[0] is not container[0]:
            renderer.set_container(*mesh)
            container = mesh
        _, values = frames.frame(index)
        image = renderer.draw(values[:, :3], field_values(values, arguments.field),
                              frames.sim_time[index])
        iio.imwrite(folder / f"frame_{k:05d}.png", image)
        if gif_frames is not None:
            gif_frames.append(image)
    elapsed = time.perf_counter() - started
    renderer.close()
    print(f"{PROG}: {len(indexes)} frames written to {folder}/frame_00000.png .. "
          f"frame_{len(indexes) - 1:05d}.png in {elapsed:.2f} s "
          f"({len(indexes) / max(elapsed, 1e-9):.1f} frames per second); field "
          f"{arguments.field}, colour range {limits[0]:.4g} to {limits[1]:.4g}", flush=True)
    if gif_frames is not None:
        fps = arguments.fps or _gif_fps(content, indexes, arguments.every)
        path = folder / "animation.gif"
        iio.imwrite(path, gif_frames, is_batch=True, duration=1000.0 / fps, loop=0)
        print(f"{PROG}: {path}: {len(gif_frames)} frames at {fps:.3g} frames per second",
              flush=True)
    return 0


def _povray(arguments, content, folder, indexes):
    from ..io.povray import (DEFAULT_AZIMUTH, DEFAULT_ELEVATION, PovrayError, render_povray,
                             write_povray_scene)

    frames = content.frames
    elevation, azimuth = arguments.camera or (DEFAULT_ELEVATION, DEFAULT_AZIMUTH)
    width, height = arguments.size or DEFAULT_POVRAY_SIZE
    started = time.perf_counter()
    paths = []
    for k, index in enumerate(indexes):
        vertices, faces = content.container(index)
        _, values = frames.frame(index)
        paths.append(write_povray_scene(folder / f"frame_{k:05d}.pov", values[:, :3], vertices,
                                        faces, content.spacing, width=width, height=height,
                                        elevation=elevation, azimuth=azimuth,
                                        sim_time=frames.sim_time[index]))
    elapsed = time.perf_counter() - started
    print(f"{PROG}: {len(paths)} POV-Ray scenes written to {folder}/frame_00000.pov .. "
          f"frame_{len(paths) - 1:05d}.pov in {elapsed:.2f} s "
          f"({len(paths) / max(elapsed, 1e-9):.1f} frames per second)", flush=True)
    if not arguments.png:
        return 0
    started = time.perf_counter()
    try:
        pngs = render_povray(paths, width, height, jobs=arguments.jobs,
                             antialias=arguments.antialias)
    except PovrayError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr, flush=True)
        return EXIT_FAILED
    elapsed = time.perf_counter() - started
    print(f"{PROG}: povray rendered {len(pngs)} PNGs ({width}x{height}) in {elapsed:.1f} s "
          f"({elapsed / max(len(pngs), 1):.2f} s per frame, "
          f"{len(pngs) / max(elapsed, 1e-9):.2f} frames per second)", flush=True)
    return 0


def _surfaces(arguments, content, folder, indexes):
    from ..io.surface import mesh_volume, reconstruct_surface, write_surface

    frames = content.frames
    started = time.perf_counter()
    volumes = []
    for k, index in enumerate(indexes):
        _, values = frames.frame(index)
        vertices, triangles = reconstruct_surface(values[:, :3], content.spacing)
        write_surface(folder / f"frame_{k:05d}.{arguments.format}", vertices, triangles,
                      arguments.format)
        volumes.append(mesh_volume(vertices, triangles))
    elapsed = time.perf_counter() - started
    print(f"{PROG}: {len(indexes)} surfaces ({arguments.format.upper()}) written to "
          f"{folder}/frame_00000.{arguments.format} .. frame_{len(indexes) - 1:05d}."
          f"{arguments.format} in {elapsed:.2f} s ({len(indexes) / max(elapsed, 1e-9):.1f} "
          f"frames per second); enclosed volume {min(volumes):.4g} to {max(volumes):.4g} m^3",
          flush=True)
    return 0


def run(arguments):
    """The command of `arguments` (from `parse_arguments`): the exit status."""
    try:
        if arguments.povray and arguments.png:
            from ..io.povray import PovrayNotFound, povray_program
            try:
                povray_program()
            except PovrayNotFound as error:
                raise _BadInput(f"--png: {error}") from None
        content = _load(arguments)
        folder = _out_dir(arguments.out)
    except _BadInput as error:
        print(f"{PROG}: error: {error}", file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT
    indexes = np.arange(0, len(content.frames), arguments.every)
    _write_index(folder, content, indexes)
    if arguments.povray:
        return _povray(arguments, content, folder, indexes)
    if arguments.surface:
        return _surfaces(arguments, content, folder, indexes)
    return _pictures(arguments, content, folder, indexes)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return run(parse_arguments(argv))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr, flush=True)
        return 130
    except BrokenPipeError:
        # output piped into a program that stopped reading
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
