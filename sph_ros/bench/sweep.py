"""Parameter studies: a study file's runs as tasks on Dask (a LocalCluster by default, any scheduler
address, or serially in this process), gathered into one CSV table with a Markdown summary and plots.

    bench sweep STUDY.yaml [--scheduler local|ADDRESS|none] [--out FOLDER] [--workers N]

A study file (YAML; every key is checked, an error names the file and the key):

    name: hydrostatic_resolution           # optional, for the summary's title
    case: hydrostatic                      # a validation case (bench/cases.py CASES) ...
    solver: dfsph                          #   its solver (default dfsph)
    resolution: 8                          #   particles per depth (default: the case's own)
    options: {duration: 0.5}               #   the case function's keyword arguments
    # scene: tank                          # ... or a scene (preset or path), with
    # duration: 1.0                        #   simulated seconds (required for a scene)
    # gravity: {tilt_deg: 10, ramp: 0.3}   #   the body force schedule (or [[t, gx, gy, gz], ...])
    # container: {pick_place: 0.3, peak_acceleration: 3, start: 0.5}   # or the container's world
    #                                      #   poses (motion.PoseTrajectory's keys), through the
    #                                      #   node's pose tracker (pose_rate Hz, pose_window s)
    overrides: {artificial_viscosity: 0.01}   # scene keys for every run
    vary:                                  # the keys that change from run to run
      resolution: [6, 8]                   #   a list
      cfl_factor: {grid: [0.1, 0.4, 4]}    #   a grid: start, stop, count (log: true for geometric)
      viscosity: {random: [1e-6, 1e-5], log: true}   # drawn `samples` times with `seed`
    samples: 3                             # joint random draws (crossed with the lists and grids)
    seed: 1
    measure: [error, metrics, density_error, cost]   # case: error, metrics; scene: force, liquid
    out: results/hydrostatic_resolution    # where the table and summary go (--out wins)

Each run's id is a hash of its settings: a sweep run again into the same folder skips the runs its
results.csv already holds, so an interrupted sweep resumes where it stopped."""
import csv
import hashlib
import itertools
import json
import math
import os
import subprocess
import time
from functools import lru_cache
from pathlib import Path

import yaml

STUDY_KEYS = ("name", "case", "scene", "solver", "resolution", "options", "duration", "gravity",
              "container", "overrides", "vary", "samples", "seed", "measure", "out", "runs")
MEASURES = {"case": ("error", "metrics", "density_error", "cost"),
            "scene": ("force", "liquid", "density_error", "cost")}
GRAVITY_KEYS = ("tilt_deg", "axis", "ramp", "g", "shake_amplitude", "shake_frequency", "shake_axis")
# a container schedule: motion.PoseTrajectory's fields, the pose samples' rate (Hz) and the tracker's
# window (s) as sim_node's container_pose input takes them, and the motion's start (s)
POSE_SAMPLING = {"pose_rate": 100.0, "pose_window": 0.1, "start": 0.0}
# the keys a run's settings carry besides scene overrides (a varied key is one of these, `options.X`,
# `gravity.X`, `container.X`, or a scene key)
RUN_KEYS = {"case": ("solver", "resolution"), "scene": ("solver", "duration")}
RESULTS = "results.csv"
G = 9.81


class StudyError(ValueError):
    """A study file that cannot be run: names the file and the key."""

    def __init__(self, source, key, message):
        self.source, self.key = source, key
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + message)


# ---- the study file ------------------------------------------------------------------------------

def load_study(source):
    """A study from a YAML path or a mapping: {'kind': 'case' | 'scene', the file's keys, 'runs':
    [settings, ...]}, every key checked. Raises StudyError naming the file and the key."""
    if isinstance(source, (str, Path)):
        label = str(source)
        try:
            data = yaml.safe_load(Path(source).read_text())
        except OSError as error:
            raise StudyError(label, None, f"cannot read the study file ({error.strerror})") from None
        except yaml.YAMLError as error:
            raise StudyError(label, None, f"not valid YAML ({error})") from None
    else:
        label, data = "<study>", source
    if not isinstance(data, dict):
        raise StudyError(label, None, "a study file is a mapping of keys (case or scene, vary, ...)")
    unknown = [key for key in data if key not in STUDY_KEYS]
    if unknown:
        raise StudyError(label, unknown[0], f"unknown key; a study file takes {', '.join(STUDY_KEYS)}")
    study = dict(data)
    study["source"] = label
    if "runs" in data:  # an explicit list of runs (the report's study): one run per entry
        runs = data["runs"]
        if not isinstance(runs, list) or not runs:
            raise StudyError(label, "runs", "must be a non-empty list of runs")
        study["kind"] = "case"
        study["runs"] = [_check_settings(label, f"runs[{i}]", {"kind": "case", **entry})
                         if isinstance(entry, dict) else _fail(label, f"runs[{i}]", "must be a mapping")
                         for i, entry in enumerate(runs)]
        study.setdefault("measure", list(MEASURES["case"]))
        _check_measure(label, study)
        return study
    if ("case" in data) == ("scene" in data):
        raise StudyError(label, "case", "give exactly one of case (a validation case) or scene")
    kind = "case" if "case" in data else "scene"
    study["kind"] = kind
    base = {"kind": kind, "solver": data.get("solver", "dfsph"),
            "overrides": dict(_mapping(label, "overrides", data.get("overrides", {})))}
    if kind == "case":
        base["case"] = data["case"]
        base["resolution"] = data.get("resolution")
        base["options"] = dict(_mapping(label, "options", data.get("options", {})))
        for key in ("duration", "gravity", "container"):
            if key in data:
                raise StudyError(label, key, "belongs to a scene study (a case has its own schedule; "
                                             "use options)")
    else:
        if "duration" not in data:
            raise StudyError(label, "duration", "a scene study needs its simulated seconds")
        base["scene"] = data["scene"]
        base["duration"] = data["duration"]
        if "gravity" in data and "container" in data:
            raise StudyError(label, "container", "give gravity (a body force schedule) or "
                                                 "container (the container's poses), not both")
        varied = data.get("vary") if isinstance(data.get("vary"), dict) else {}
        if "container" in data or any(str(k).startswith("container.") for k in varied):
            base["container"] = dict(_mapping(label, "container", data.get("container", {})))
        else:
            base["gravity"] = data.get("gravity", {})
            table = [k for k in varied if str(k).startswith("gravity.")]
            if table and isinstance(base["gravity"], list):
                raise StudyError(label, f"vary.{table[0]}", "the gravity schedule is a table of "
                                 "[t, gx, gy, gz]; vary its keys with a mapping schedule instead")
        for key in ("resolution", "options"):
            if key in data:
                raise StudyError(label, key, "belongs to a case study (a scene's resolution is its "
                                             "particle_spacing override)")
    vary = _mapping(label, "vary", data.get("vary", {}))
    lists, randoms = {}, {}
    for key, spec in vary.items():
        _check_varied_key(label, kind, key)
        if isinstance(spec, list):
            if not spec:
                raise StudyError(label, f"vary.{key}", "an empty list")
            lists[key] = spec
        elif isinstance(spec, dict) and "grid" in spec:
            lists[key] = _grid(label, key, spec)
        elif isinstance(spec, dict) and ("random" in spec or "choice" in spec):
            randoms[key] = _random_spec(label, key, spec)
        else:
            raise StudyError(label, f"vary.{key}", "must be a list, {grid: [start, stop, count]}, "
                                                   "{random: [low, high]} or {choice: [a, b, ...]}")
    samples = data.get("samples")
    if randoms and (not isinstance(samples, int) or isinstance(samples, bool) or samples < 1):
        raise StudyError(label, "samples", "random keys need samples: a whole number >= 1")
    if not randoms and samples is not None:
        raise StudyError(label, "samples", "given, but no key of vary is random")
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise StudyError(label, "seed", "must be a whole number")
    study["varied"] = list(vary)
    study.setdefault("measure", list(MEASURES[kind]))
    _check_measure(label, study)
    draws = _draw(randoms, samples or 1, seed) if randoms else [{}]
    runs = []
    for combination in itertools.product(*lists.values()):
        for draw in draws:
            values = dict(zip(lists, combination), **draw)
            settings = json.loads(json.dumps(base))  # a deep copy
            for key, value in values.items():
                _apply(settings, key, value)
            runs.append(_check_settings(label, None, settings))
    study["runs"] = runs
    return study


def _fail(label, key, message):
    raise StudyError(label, key, message)


def _mapping(label, key, value):
    if not isinstance(value, dict):
        raise StudyError(label, key, f"must be a mapping, got {value!r}")
    return value


def _check_measure(label, study):
    measure = study["measure"]
    allowed = MEASURES[study["kind"]]
    if not isinstance(measure, list) or not measure:
        raise StudyError(label, "measure", f"must be a list of {', '.join(allowed)}")
    bad = [m for m in measure if m not in allowed]
    if bad:
        raise StudyError(label, "measure", f"{bad[0]!r} is not measured for a {study['kind']} study; "
                                           f"choose from {', '.join(allowed)}")


def _check_varied_key(label, kind, key):
    from ..scene.schema import SCHEMA

    if key in RUN_KEYS[kind]:
        return
    head, _, tail = key.partition(".")
    if kind == "case" and head == "options" and tail:
        return
    if kind == "scene" and head == "gravity" and tail in GRAVITY_KEYS:
        return
    if kind == "scene" and head == "container" and tail in container_keys():
        return
    if key in SCHEMA:
        return
    extra = ("options.<argument>" if kind == "case" else
             f"gravity.<{'|'.join(GRAVITY_KEYS)}>, container.<{'|'.join(container_keys())}>")
    raise StudyError(label, f"vary.{key}", f"unknown key: vary takes {', '.join(RUN_KEYS[kind])}, "
                                           f"{extra} or a scene key (docs/scene_keys.md)")


def _grid(label, key, spec):
    where = f"vary.{key}.grid"
    grid = spec["grid"]
    extra = [k for k in spec if k not in ("grid", "log")]
    if extra:
        raise StudyError(label, f"vary.{key}.{extra[0]}", "unknown key; a grid takes grid and log")
    if (not isinstance(grid, list) or len(grid) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in grid)
            or not isinstance(grid[2], int) or grid[2] < 1):
        raise StudyError(label, where, f"must be [start, stop, count] with a whole count >= 1, "
                                       f"got {grid!r}")
    start, stop, count = grid
    log = bool(spec.get("log", False))
    if log and (start <= 0 or stop <= 0):
        raise StudyError(label, where, "a log grid needs start and stop > 0")
    if count == 1:
        return [start]
    values = []
    for i in range(count):
        f = i / (count - 1)
        value = (start * (stop / start) ** f) if log else start + (stop - start) * f
        values.append(_tidy(value, integers=all(isinstance(v, int) for v in grid) and not log))
    return values


def _random_spec(label, key, spec):
    extra = [k for k in spec if k not in ("random", "choice", "log")]
    if extra:
        raise StudyError(label, f"vary.{key}.{extra[0]}", "unknown key; a random key takes random "
                                                          "(or choice) and log")
    if "choice" in spec:
        if not isinstance(spec["choice"], list) or not spec["choice"]:
            raise StudyError(label, f"vary.{key}.choice", "must be a non-empty list")
        return ("choice", spec["choice"], False)
    bounds = spec["random"]
    if (not isinstance(bounds, list) or len(bounds) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in bounds)
            or not bounds[0] < bounds[1]):
        raise StudyError(label, f"vary.{key}.random", f"must be [low, high] with low < high, "
                                                      f"got {bounds!r}")
    log = bool(spec.get("log", False))
    if log and bounds[0] <= 0:
        raise StudyError(label, f"vary.{key}.random", "a log range needs low > 0")
    return ("uniform", bounds, log)


def _draw(randoms, samples, seed):
    """`samples` joint draws of the random keys, from one seeded generator (the same study gives the
    same runs, and so the same run ids for resume)."""
    import numpy as np

    generator = np.random.default_rng(seed)
    draws = []
    for _ in range(samples):
        draw = {}
        for key, (kind, values, log) in randoms.items():
            if kind == "choice":
                draw[key] = values[int(generator.integers(len(values)))]
            else:
                low, high = values
                u = float(generator.random())
                value = math.exp(math.log(low) + u * math.log(high / low)) if log else low + u * (high - low)
                draw[key] = _tidy(value)
        draws.append(draw)
    return draws


def _tidy(value, integers=False):
    """Six significant digits (so that values print, hash and read back the same)."""
    if integers:
        return int(round(value))
    return float(f"{value:.6g}")


def _apply(settings, key, value):
    head, _, tail = key.partition(".")
    if key in RUN_KEYS[settings["kind"]]:
        settings[key] = value
    elif head == "options" and tail:
        settings["options"][tail] = value
    elif head in ("gravity", "container") and tail:
        if not isinstance(settings.get(head), dict):
            settings[head] = {}
        settings[head][tail] = value
    else:
        settings["overrides"][key] = value
    settings.setdefault("varied", {})[key] = value


def _check_settings(label, where, settings):
    """One run's settings checked before anything runs: the case or scene, solver and schedule."""
    from .cases import CASES, SOLVERS

    prefix = f"{where}." if where else ""
    settings.setdefault("solver", "dfsph")
    settings.setdefault("overrides", {})
    if settings["solver"] not in SOLVERS:
        raise StudyError(label, prefix + "solver", f"{settings['solver']!r} is not a solver; "
                                                   f"choose from {', '.join(SOLVERS)}")
    if settings["kind"] == "case":
        settings.setdefault("options", {})
        settings.setdefault("resolution", None)
        unknown = [k for k in settings if k not in ("kind", "case", "solver", "resolution", "options",
                                                    "overrides", "varied")]
        if unknown:
            raise StudyError(label, prefix + unknown[0], "unknown key of a run")
        if settings.get("case") not in CASES:
            raise StudyError(label, prefix + "case", f"{settings.get('case')!r} is not a validation "
                                                     f"case; choose from {', '.join(sorted(CASES))}")
        resolution = settings["resolution"]
        if resolution is not None and (not isinstance(resolution, int) or isinstance(resolution, bool)
                                       or resolution < 2):
            raise StudyError(label, prefix + "resolution", f"must be a whole number >= 2, got "
                                                           f"{resolution!r}")
    else:
        duration = settings["duration"]
        if not isinstance(duration, (int, float)) or isinstance(duration, bool) or not duration > 0:
            raise StudyError(label, prefix + "duration", f"must be seconds > 0, got {duration!r}")
        if "container" in settings:
            if "gravity" in settings:
                raise StudyError(label, prefix + "container", "a run takes gravity or container, "
                                                              "not both")
            container_schedule(settings["container"], label)  # raises on a bad schedule
        else:
            gravity_schedule(settings["gravity"], label)
    from ..scene.schema import SCHEMA

    for key, value in settings["overrides"].items():
        if key not in SCHEMA:
            raise StudyError(label, prefix + f"overrides.{key}", "not a scene key (docs/scene_keys.md)")
        fixed = SCHEMA[key]
        if settings["solver"] in fixed.fixed_for and value != fixed.per_solver[settings["solver"]]:
            # the scene loader would refuse the run; say so before anything runs
            raise StudyError(label, prefix + f"overrides.{key}",
                             f"{settings['solver']} fixes {key} at "
                             f"{fixed.per_solver[settings['solver']]!r}, got {value!r}")
    return settings


def gravity_schedule(spec, label="<study>"):
    """The body force (m/s^2, container frame) as a function of time from a study's `gravity`:
    {} (plain -g z), {tilt_deg, axis: x|y, ramp, g, shake_amplitude (m), shake_frequency (Hz),
    shake_axis: x|y|z} (the container's roll (axis x) or pitch (axis y) of tilt_deg, REP 103, eased
    in over `ramp` s, plus a sinusoidal shake of the container), or
    [[t, gx, gy, gz], ...] (linear between the points, held after the last)."""
    from ..motion import rotation_from_rpy
    from .cases import smooth_ramp

    if isinstance(spec, list):
        if not spec or not all(isinstance(row, list) and len(row) == 4 and all(map(_is_number, row))
                               for row in spec):
            raise StudyError(label, "gravity", "a schedule is a list of [t, gx, gy, gz] (numbers: "
                                               "s, m/s^2)")
        times = [row[0] for row in spec]
        if times != sorted(times):
            raise StudyError(label, "gravity", "the schedule's times must increase")

        def table(t):
            if t <= times[0]:
                return tuple(spec[0][1:])
            for a, b in zip(spec, spec[1:]):
                if t <= b[0]:
                    f = (t - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 1.0
                    return tuple(a[i] + f * (b[i] - a[i]) for i in (1, 2, 3))
            return tuple(spec[-1][1:])
        return table
    if not isinstance(spec, dict):
        raise StudyError(label, "gravity", "must be a mapping or a list of [t, gx, gy, gz]")
    unknown = [k for k in spec if k not in GRAVITY_KEYS]
    if unknown:
        raise StudyError(label, f"gravity.{unknown[0]}", f"unknown key; gravity takes "
                                                         f"{', '.join(GRAVITY_KEYS)}")
    for key in ("tilt_deg", "ramp", "g", "shake_amplitude", "shake_frequency"):
        if key in spec and not _is_number(spec[key]):
            raise StudyError(label, f"gravity.{key}", f"must be a number, got {spec[key]!r}")
    for key in ("ramp", "shake_amplitude", "shake_frequency"):
        if spec.get(key, 0.0) < 0:
            raise StudyError(label, f"gravity.{key}", f"must be >= 0, got {spec[key]!r}")
    tilt = math.radians(float(spec.get("tilt_deg", 0.0)))
    axis = spec.get("axis", "x")
    shake_axis = spec.get("shake_axis", "x")
    if axis not in ("x", "y"):
        raise StudyError(label, "gravity.axis", f"must be x (roll) or y (pitch), got {axis!r}")
    if shake_axis not in ("x", "y", "z"):
        raise StudyError(label, "gravity.shake_axis", f"must be x, y or z, got {shake_axis!r}")
    ramp = float(spec.get("ramp", 0.0))
    g = float(spec.get("g", G))
    amplitude = float(spec.get("shake_amplitude", 0.0))
    omega = 2.0 * math.pi * float(spec.get("shake_frequency", 0.0))

    def schedule(t):
        angle = tilt * (smooth_ramp(t, ramp) if ramp > 0 else 1.0)
        # the container turned by `angle` about its own `axis` (REP 103, as tilt --roll/--pitch):
        # the body force is R^T g, a roll about x sending it along -y
        turned = rotation_from_rpy(angle, 0.0) if axis == "x" else rotation_from_rpy(0.0, angle)
        force = [float(v) for v in turned.T @ (0.0, 0.0, -g)]
        if amplitude and omega:  # the container at x = A sin(w t): the body force is -x''
            force["xyz".index(shake_axis)] += amplitude * omega ** 2 * math.sin(omega * t)
        return tuple(force)
    return schedule


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def container_keys():
    from dataclasses import fields

    from ..motion import PoseTrajectory

    return tuple(f.name for f in fields(PoseTrajectory)) + tuple(POSE_SAMPLING)


def container_schedule(spec, label="<study>"):
    """(motion.PoseTrajectory, pose_rate Hz, pose_window s, start s) from a study's `container`:
    the container's world poses from `start` on (before it: at rest in its pose at t = 0)."""
    from ..motion import PoseTrajectory

    if not isinstance(spec, dict):
        raise StudyError(label, "container", "must be a mapping of motion.PoseTrajectory's keys")
    allowed = container_keys()
    unknown = [k for k in spec if k not in allowed]
    if unknown:
        raise StudyError(label, f"container.{unknown[0]}", f"unknown key; container takes "
                                                           f"{', '.join(allowed)}")
    for key, value in spec.items():
        if key == "spin":
            if not isinstance(value, bool):
                raise StudyError(label, "container.spin", f"must be true or false, got {value!r}")
        elif key == "pick_place" and value is None:
            continue
        elif not _is_number(value):
            raise StudyError(label, f"container.{key}", f"must be a number, got {value!r}")
    positive = ("period", "frequency", "peak_acceleration", "pose_rate", "pose_window", "pick_place")
    for key in positive:
        if spec.get(key) is not None and not spec[key] > 0:
            raise StudyError(label, f"container.{key}", f"must be > 0, got {spec[key]!r}")
    for key in ("circle_radius", "start"):
        if key in spec and not spec[key] >= 0:
            raise StudyError(label, f"container.{key}", f"must be >= 0, got {spec[key]!r}")
    sampling = {key: float(spec.get(key, default)) for key, default in POSE_SAMPLING.items()}
    trajectory = PoseTrajectory(**{k: v for k, v in spec.items() if k not in POSE_SAMPLING})
    return trajectory, sampling["pose_rate"], sampling["pose_window"], sampling["start"]


def run_id(settings):
    """A short hash of a run's settings: the same run in a later sweep has the same id."""
    text = json.dumps({k: v for k, v in settings.items() if k != "varied"}, sort_keys=True,
                      default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


# ---- one run (on a worker) -----------------------------------------------------------------------

@lru_cache(maxsize=1)
def git_revision():
    """`git rev-parse HEAD` of the source tree this package runs from, or 'unknown'."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def execute_run(settings, measure=None, threads=None):
    """Run one study run on `threads` Numba threads (None: the process's) and return its row:
    settings, figures, status 'ok' or 'failed' with the message, the worker's machine line, wall
    time and git revision. Never raises for a run that fails or blows up: the sweep records it and
    goes on."""
    from . import machine

    with machine.numba_threads(threads):
        return _execute_run(settings, measure)


def _execute_run(settings, measure):
    import numba

    from . import machine

    started = time.perf_counter()
    row = {"run_id": run_id(settings), "status": "ok", "message": ""}
    try:
        if settings["kind"] == "case":
            figures = _run_case(settings, measure)
        else:
            figures = _run_scene(settings, measure)
        row.update(figures)
    except Exception as error:  # SimulationUnstable, SceneError, a case's own failure: all recorded
        row["status"] = "failed"
        row["message"] = f"{type(error).__name__}: {error}".replace("\n", " ")
    row["task_wall_s"] = round(time.perf_counter() - started, 3)
    row["numba_threads"] = numba.get_num_threads()
    row["machine"] = machine.summary()
    row["host"] = os.uname().nodename
    row["pid"] = os.getpid()
    row["git_revision"] = git_revision()
    return row


def _run_case(settings, measure):
    from .cases import run_case

    measure = measure or MEASURES["case"]
    r = run_case(settings["case"], settings["solver"], settings["resolution"],
                 dict(settings["overrides"]), **settings["options"])
    out = {"particles": r["particles"], "spacing": r["spacing"], "kernel": r["kernel"],
           "boundary": r["boundary"]}
    if "error" in measure:
        out.update(error=r["error"], error_metric=r["error_metric"])
    if "metrics" in measure:
        out.update({f"metric.{k}": v for k, v in r["metrics"].items()})
    if "density_error" in measure:
        out.update({k: r[k] for k in ("density_error_avg", "density_error_max", "compression_avg",
                                      "compression_max")})
    if "cost" in measure:
        out.update({k: r[k] for k in ("wall_s", "sim_s", "rtf", "compile_s", "steps")})
        out["wall_per_sim_s"] = r["wall_s"] / r["sim_s"]
    out["dt_mode"] = r["dt_mode"]
    return out


def _run_scene(settings, measure):
    """A scene under the study's gravity schedule for `duration` s; the force is the liquid's mean
    push on the container over the last quarter of the run (against the liquid's weight)."""
    import numpy as np

    from ..core.frame import mean_wrench
    from ..simulation import Simulation
    from .cases import Run

    measure = measure or MEASURES["scene"]
    overrides = dict(settings["overrides"], solver=settings["solver"])
    sim = Simulation.from_scene(settings["scene"], overrides)
    duration = float(settings["duration"])
    if "container" in settings:
        schedule = _pose_schedule(sim, settings["container"])
    else:
        schedule = gravity_schedule(settings["gravity"])
    window = {}

    def observe(s):
        if "start" not in window and s.time >= 0.75 * duration:
            window["start"] = s.container_load()
            window["gravity"] = []
        if "gravity" in window:
            window["gravity"].append(s.gravity)

    run = Run(sim, duration, gravity=schedule, observe=observe, density_every=5).go()
    figures = run.figures()
    out = {"particles": sim.particle_count}
    if "force" in measure:
        force, torque = mean_wrench(window["start"], sim.container_load())
        liquid = sim.liquid_state()
        weight = liquid.mass * np.asarray(window["gravity"]).mean(axis=0)
        out.update({f"force_{a}": float(v) for a, v in zip("xyz", force)})
        out.update({f"torque_{a}": float(v) for a, v in zip("xyz", torque)})
        # the liquid at rest pushes the container with its weight, M g_b
        out["force_error"] = float(np.linalg.norm(np.asarray(force) - weight) /
                                   max(np.linalg.norm(weight), 1e-12))
    if "liquid" in measure:
        liquid = sim.liquid_state()
        out.update(mass=float(liquid.mass), spilled_mass=float(liquid.spilled_mass),
                   fill_fraction=float(liquid.fill_fraction),
                   **{f"center_{a}": float(v) for a, v in zip("xyz", liquid.center_of_mass)})
    if "density_error" in measure:
        out.update({k: figures[k] for k in ("density_error_avg", "density_error_max",
                                            "compression_avg", "compression_max")})
    if "cost" in measure:
        out.update({k: figures[k] for k in ("wall_s", "sim_s", "rtf", "compile_s", "steps")})
        out["wall_per_sim_s"] = figures["wall_s"] / figures["sim_s"]
    return out


def _pose_schedule(sim, spec):
    """The body force of a `container` schedule (and the frame's turning, set on `sim` before each
    step): the trajectory's poses sampled at pose_rate into the node's tracker (bench/robot_cases.py
    PoseDrive)."""
    import numpy as np

    from ..core.frame import STILL
    from .robot_cases import PoseDrive

    trajectory, rate, window, start = container_schedule(spec)
    drive = PoseDrive(lambda t: (trajectory.position(t), trajectory.rotation(t)), start,
                      1.0 / rate, window)
    resting = trajectory.rotation(0.0).T @ np.array([0.0, 0.0, -G])

    def schedule(t):
        motion = drive(t)
        if motion is None:  # before the start: at rest in the first pose
            sim.frame_motion = STILL
            return tuple(resting)
        sim.frame_motion = motion.frame_motion
        return tuple(motion.body_force)
    return schedule


# ---- the schedulers ------------------------------------------------------------------------------

class Scheduler:
    """Where the runs go: 'none' (serially in this process), 'local' (a LocalCluster of single-threaded
    worker processes, one per core, each with NUMBA_NUM_THREADS=1 so the runs do not fight over
    cores) or a scheduler's address (its workers keep their own Numba threads)."""

    def __init__(self, spec="local", workers=None, log=print):
        self.spec, self.log = spec, log
        self.client = self.cluster = None
        self.threads = None  # each run's Numba threads (None: the worker's own)
        self.workers = workers or os.cpu_count() or 1
        self.description = "serial, in this process"

    def __enter__(self):
        if self.spec == "none":
            import numba

            self.description = f"serial, in this process ({numba.get_num_threads()} Numba threads)"
            return self
        from distributed import Client, LocalCluster

        if self.spec == "local":
            # One process per worker, one thread each: a run's kernels then get one core. The
            # worker may import numba (through this command's own module) before the nanny's
            # environment applies, so each run also sets its thread count itself.
            self.threads = 1
            self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                        host="127.0.0.1", dashboard_address=None,
                                        env={"NUMBA_NUM_THREADS": "1"})
            self.client = Client(self.cluster)
            self.description = (f"LocalCluster, {self.workers} worker processes x 1 thread, "
                                f"NUMBA_NUM_THREADS=1 in each")
        else:
            self.client = Client(self.spec, timeout="20s")
            info = self.client.scheduler_info()["workers"]
            threads = sum(w.get("nthreads", 1) for w in info.values())
            self.description = (f"scheduler {self.spec}, {len(info)} workers, {threads} threads "
                                f"(their own NUMBA_NUM_THREADS)")
            if any(w.get("nthreads", 1) > 1 for w in info.values()):
                # two runs in one process share Numba's thread pool, whose default layer is not
                # safe to enter from two threads at once
                self.log("warning: some workers have several threads; start them with "
                         "`dask worker ADDRESS --nthreads 1` (one run per process)", flush=True)
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def run(self, runs, measure):
        """Yield each run's row as it completes (any order)."""
        if self.client is None:
            for settings in runs:
                yield settings, execute_run(settings, measure)
            return
        from distributed import as_completed

        # pure=False: a rerun is a new measurement, not a cached result; each run one task
        futures = {self.client.submit(execute_run, settings, measure, self.threads, pure=False,
                                      key=f"run-{run_id(settings)}"): settings for settings in runs}
        for future in as_completed(futures):
            settings = futures[future]
            try:
                row = future.result()
            except Exception as error:  # the worker died (memory, a crash): recorded as failed
                row = {"run_id": run_id(settings), "status": "failed",
                       "message": f"{type(error).__name__}: {error}".replace("\n", " ")}
            yield settings, row


# ---- the sweep -----------------------------------------------------------------------------------

def settings_columns(settings):
    """The run's settings as table columns: what it runs and each varied key's value."""
    columns = {"kind": settings["kind"], "solver": settings["solver"]}
    if settings["kind"] == "case":
        columns.update(case=settings["case"], resolution=settings["resolution"])
    else:
        columns.update(scene=settings["scene"], duration=settings["duration"])
    for key, value in settings.get("varied", {}).items():
        columns[f"vary.{key}"] = value
    columns["settings"] = json.dumps({k: v for k, v in settings.items() if k != "varied"},
                                     sort_keys=True)
    return columns


def read_results(path):
    """The rows of a results.csv ({} if there is none), numbers read back as numbers."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def _number(text):
    if text in ("", None):
        return text
    try:
        value = float(text)
    except (TypeError, ValueError):
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


def write_results(rows, path):
    """Every row in one CSV (the union of their columns, settings first); written to a temporary
    file and renamed, so that an interrupted sweep leaves a whole table."""
    order = []
    for row in rows:
        order += [k for k in row if k not in order]
    path = Path(path)
    temporary = path.with_suffix(".csv.tmp")
    with open(temporary, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=order)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k, "") for k in order})
    os.replace(temporary, path)


def sweep(study, out=None, scheduler="local", workers=None, log=print, retry_failed=False):
    """Run a study (a path or `load_study`'s result) and write out/results.csv, summary.md and the
    plots. Runs already in out/results.csv are skipped (failed ones too unless `retry_failed`).
    Returns {'rows': every row, 'executed': run ids run now, 'skipped': ids skipped, 'out': folder,
    'elapsed_s', 'scheduler': its description}."""
    if not isinstance(study, dict) or "runs" not in study:
        study = load_study(study)
    folder = Path(out or study.get("out") or f"results/{study.get('name', 'sweep')}")
    folder.mkdir(parents=True, exist_ok=True)
    table = folder / RESULTS
    rows = read_results(table)
    if retry_failed:
        rows = [r for r in rows if r.get("status") == "ok"]
    done = {r["run_id"] for r in rows}
    runs, seen = [], set()
    for settings in study["runs"]:
        identity = run_id(settings)
        if identity not in done and identity not in seen:  # a study may list a run twice
            runs.append(settings)
            seen.add(identity)
    skipped = sorted({run_id(s) for s in study["runs"]} & done)
    started = time.perf_counter()
    executed = []
    with Scheduler(scheduler, workers=workers, log=log) as where:
        log(f"sweep {study.get('name') or study['source']}: {len(runs)} runs to do"
            + (f", {len(skipped)} already in {table}" if skipped else "") + f"; {where.description}",
            flush=True)
        failed = 0
        try:
            for count, (settings, row) in enumerate(where.run(runs, study["measure"]), 1):
                row = {"run_id": row["run_id"], "status": row["status"], "message": row["message"],
                       **settings_columns(settings),
                       **{k: v for k, v in row.items() if k not in ("run_id", "status", "message")}}
                rows.append(row)
                executed.append(row["run_id"])
                failed += row["status"] != "ok"
                write_results(rows, table)  # after every run: an interruption keeps what finished
                elapsed = time.perf_counter() - started
                left = elapsed / count * (len(runs) - count)
                log(f"[{count}/{len(runs)}] {elapsed:.0f} s elapsed, about {left:.0f} s left"
                    + (f", {failed} failed" if failed else "") + f": {_label(row)}", flush=True)
        except KeyboardInterrupt:
            log(f"interrupted: {len(executed)} runs recorded in {table}; run the sweep again to "
                f"resume", flush=True)
            raise
    elapsed = time.perf_counter() - started
    wanted = {run_id(s) for s in study["runs"]}
    mine = [r for r in rows if r["run_id"] in wanted]
    plots = write_summary(study, mine, folder, elapsed, where.description, len(executed),
                          len(skipped))
    log(f"wrote {table}, {folder / 'summary.md'} and {len(plots)} plots in {elapsed:.0f} s",
        flush=True)
    return {"rows": mine, "executed": executed, "skipped": skipped, "out": folder,
            "elapsed_s": elapsed, "scheduler": where.description}


def _label(row):
    what = row.get("case") or row.get("scene")
    varied = " ".join(f"{k[5:]}={row[k]}" for k in row if k.startswith("vary."))
    head = f"{row['run_id']} {what} {row['solver']}" + (f" res {row['resolution']}"
                                                        if row.get("resolution") not in (None, "") else "")
    if row["status"] != "ok":
        return f"{head} {varied}: FAILED {row['message'][:160]}"
    figure = (f"error {row['error']:.4g}" if isinstance(row.get("error"), float)
              else f"force error {row['force_error']:.4g}" if isinstance(row.get("force_error"), float)
              else "")
    return f"{head} {varied}: ok {figure} ({row.get('task_wall_s', 0):.1f} s)"


# ---- the summary ---------------------------------------------------------------------------------

MAIN_FIGURES = ("error", "force_error", "density_error_avg", "compression_max", "spilled_mass",
                "wall_per_sim_s", "rtf")


def write_summary(study, rows, folder, elapsed_s, scheduler, executed, skipped):
    """summary.md (settings, failures, a table of the main figures) and one plot per figure: the
    figure against each varied key, one panel per key."""
    folder = Path(folder)
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] != "ok"]
    varied = [c for c in (rows[0] if rows else {}) if c.startswith("vary.")]
    for r in rows:
        varied += [c for c in r if c.startswith("vary.") and c not in varied]
    figures = [f for f in MAIN_FIGURES if any(isinstance(r.get(f), (int, float)) for r in ok)]
    figures += sorted({k for r in ok for k in r if k.startswith("metric.")})
    lines = [f"# Study {study.get('name') or study['source']}", "",
             f"Study file: `{study['source']}`; {len(rows)} runs: {len(ok)} ok, {len(failed)} failed "
             f"({executed} run now, {skipped} from earlier sweeps); this sweep took {elapsed_s:.0f} s "
             f"on {scheduler}.", ""]
    # each row's machine line ends in its load average; the machines are the lines without it
    machines = sorted({str(r.get("machine", "")).split(", load ")[0] for r in rows})
    lines += ["Machines: " + "; ".join(machines) + " (each row's load average in results.csv).",
              "Git revisions: " + ", ".join(sorted({str(r.get('git_revision', '')) for r in rows}))
              + ".", ""]
    shown = ["case" if study["kind"] == "case" else "scene", "solver"]
    if study["kind"] == "case":
        shown.append("resolution")
    shown += [c for c in varied if c[5:] not in shown]
    columns = shown + ["particles"] + figures[:6] + ["task_wall_s"]
    lines.append("| " + " | ".join(c.replace("vary.", "") for c in columns) + " |")
    lines.append("|" + "---|" * len(columns))
    for r in ok:
        lines.append("| " + " | ".join(_cell(r.get(c)) for c in columns) + " |")
    if failed:
        lines += ["", "## Runs that failed", ""]
        lines += [f"- {r['run_id']} {_label(r).split(': ', 1)[0]}: {r['message']}" for r in failed]
    plots = []
    if varied and ok:
        for figure in figures:
            name = f"plot_{figure.replace('.', '_')}.png"
            if _plot(ok, figure, varied, folder / name):
                plots.append(name)
        if plots:
            lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in plots]
    (folder / "summary.md").write_text("\n".join(lines) + "\n")
    return plots


def _cell(value):
    if isinstance(value, float):
        return f"{value:.4g}"
    return "" if value is None else str(value)


def _plot(rows, figure, varied, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = [r for r in rows if isinstance(r.get(figure), (int, float)) and math.isfinite(r[figure])]
    if not points:
        return False
    panels, axes = plt.subplots(1, len(varied), figsize=(4.2 * len(varied), 3.4), squeeze=False)
    for axis, key in zip(axes[0], varied):
        values = [r.get(key) for r in points]
        if all(isinstance(v, (int, float)) for v in values):
            axis.plot(values, [r[figure] for r in points], "o", alpha=0.8)
        else:  # a categorical key (a solver, a kernel): one column per value
            names = sorted({str(v) for v in values})
            axis.plot([names.index(str(v)) for v in values], [r[figure] for r in points], "o",
                      alpha=0.8)
            axis.set_xticks(range(len(names)), names)
        axis.set_xlabel(key[5:])
        axis.set_ylabel(figure)
        axis.grid(True, alpha=0.3)
    panels.suptitle(f"{figure} against each varied key")
    panels.tight_layout()
    panels.savefig(path, dpi=100)
    plt.close(panels)
    return True
