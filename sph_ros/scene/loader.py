"""Scene files: find them (presets), read them (YAML, with line numbers), apply overrides, check every
key against `schema.SCHEMA` and fill the defaults.

    config = load_scene("tank")                                # preset: config/scenes/tank.yaml
    config = load_scene("my_scene.yaml", {"particle_spacing": 0.02, "container.headroom": 0.1})

Every problem raises `SceneError` naming the file and the key. `load_scene` does not read mesh files
beyond checking that they exist; `build_scene` (builder.py) reads them.
"""
import copy
import difflib
import os
import re
from pathlib import Path

import yaml

from . import defaults
from .errors import SceneError
from .schema import (COMPUTED, FLUID_KINDS, GROUPS, REQUIRED, SCHEMA, SOLVER_SETTINGS, SOLVERS,
                     TOP_LEVEL, Invalid, children, container_keys, value_text)

PRESET_FOLDER = "scenes"


# ---- where the presets live ----------------------------------------------------------------------

def config_dir():
    """The package's config/ folder: the source tree's when this package is used from its source
    (editable install, tests), else the installed share folder (colcon: share/sph_ros/config)."""
    return find_config_dir(Path(__file__).resolve().parents[2])


def find_config_dir(source_tree):
    """config/ next to the sph_ros package in `source_tree` if there is one, else the share folder
    that ament_index_python knows for sph_ros."""
    source_tree = Path(source_tree)
    candidate = source_tree / "config"
    if (candidate / PRESET_FOLDER).is_dir() and (source_tree / "sph_ros").is_dir():
        return candidate
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("sph_ros")) / "config"
    except Exception as error:  # ImportError, PackageNotFoundError, a missing AMENT_PREFIX_PATH
        raise SceneError("<presets>", None,
                         f"cannot find the scene presets: no {candidate / PRESET_FOLDER} and no "
                         f"installed share folder of sph_ros ({error})") from None


def presets_dir():
    return config_dir() / PRESET_FOLDER


def list_presets():
    """Names of the shipped scenes (config/scenes/*.yaml without the suffix)."""
    return sorted(path.stem for path in presets_dir().glob("*.yaml"))


def _shown_path(path):
    """A path as error messages show it: relative to the working folder when it lies below it."""
    path = Path(path)
    try:
        relative = os.path.relpath(path.resolve(), Path.cwd())
    except ValueError:  # another drive (Windows)
        return str(path)
    return str(path.resolve()) if relative.startswith("..") else relative


def _is_preset_name(source):
    return not any(sep in source for sep in ("/", "\\")) and not source.endswith((".yaml", ".yml"))


# ---- YAML with line numbers ---------------------------------------------------------------------

class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e-3 and 5E+4 as numbers (YAML 1.1 wants a dot in a float)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _node_lines(node, path, lines, label):
    """Record the line of every key (and list item) below `node`; reject keys given twice."""
    if isinstance(node, yaml.MappingNode):
        seen = set()
        for key_node, value_node in node.value:
            key = key_node.value
            if key in seen:
                raise SceneError(label, _shown_key(path + (key,)), "given twice in the same mapping",
                                 line=key_node.start_mark.line + 1)
            seen.add(key)
            lines[path + (key,)] = key_node.start_mark.line + 1
            _node_lines(value_node, path + (key,), lines, label)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            lines[path + (index,)] = item.start_mark.line + 1
            _node_lines(item, path + (index,), lines, label)


def read_yaml(path, label):
    """(data, lines): the parsed YAML file and {key path: 1-based line}."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise SceneError(label, None, f"cannot read the scene file ({error})") from None
    try:
        loader = _Loader(text)
    except yaml.YAMLError as error:  # a character YAML does not allow
        raise SceneError(label, None, f"bad YAML: {error}") from None
    try:
        node = loader.get_single_node()
        if node is None:
            raise SceneError(label, None, "the scene file is empty")
        lines = {}
        _node_lines(node, (), lines, label)
        data = loader.construct_document(node)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        reason = "bad YAML syntax: " + " ".join(
            str(part) for part in (error.context, error.problem) if part)
        raise SceneError(label, None, reason, line=mark.line + 1 if mark else None) from None
    except yaml.YAMLError as error:
        raise SceneError(label, None, f"bad YAML: {error}") from None
    finally:
        loader.dispose()
    return data, lines


# ---- key paths ------------------------------------------------------------------------------------

def _shown_key(path):
    """('fluid', 0, 'box', 'min') -> 'fluid[0].box.min'."""
    text = ""
    for part in path:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += ("." if text else "") + str(part)
    return text


def _schema_name(path):
    return ".".join(str(part) for part in path if not isinstance(part, int))


def _parse_dotted(dotted):
    """'fluid[0].box.max' or 'fluid.0.box.max' -> ('fluid', 0, 'box', 'max')."""
    parts = re.findall(r"[^.\[\]]+", str(dotted))
    # ASCII digits only: str.isdigit also accepts '¹', which int() refuses
    return tuple(int(part) if re.fullmatch("[0-9]+", part) else part for part in parts)


def _plain(value):
    """Overrides may come from numpy or ROS: make them plain Python (lists, floats, ...)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, tuple):
        return [_plain(item) for item in value]
    if isinstance(value, list):
        return [_plain(item) for item in value]
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    return value


def parse_override(text):
    """'key=value' (value in YAML, e.g. 'gravity=[0, 0, -5]') -> (key, value), for command lines."""
    key, sep, value = str(text).partition("=")
    if not sep or not key.strip():
        raise SceneError("<overrides>", None, f"an override must look like key=value, got {text!r}")
    return key.strip(), yaml.load(value, Loader=_Loader)


# ---- the checking context --------------------------------------------------------------------------

class Context:
    """Where a scene came from, to name the file, key and line in every error. `file_solver`: the
    scene's own `solver` before overrides (None: the same as the run's). `aliases`: {top-level path:
    the path of the solvers section it was taken from}, so that an error names the key as written."""

    def __init__(self, label, lines=None, base_dir=None, overridden=(), file_solver=None):
        self.label = label
        self.lines = lines or {}
        self.base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
        self.overridden = set(overridden)
        self.file_solver = file_solver
        self.aliases = {}

    def is_overridden(self, path):
        """True where an override set `path` or a mapping holding it."""
        path = tuple(path)
        return any(path[:len(changed)] == changed for changed in self.overridden)

    def fail(self, path, reason):
        path = tuple(path)
        for n in range(len(path), 0, -1):
            if path[:n] in self.aliases:
                path = self.aliases[path[:n]] + path[n:]
                break
        # a key set by an override, inside one, or holding one (a region whose min was overridden)
        from_override = bool(path) and any(path[:len(changed)] == changed or changed[:len(path)] == path
                                           for changed in self.overridden)
        if from_override:
            raise SceneError(f"{self.label} (overrides)", _shown_key(path) or None, reason)
        line = None
        for n in range(len(path), 0, -1):
            if path[:n] in self.lines:
                line = self.lines[path[:n]]
                break
        raise SceneError(self.label, _shown_key(path) or None, reason, line=line)

    def check(self, path, value, name=None):
        """`value` checked against the schema key `name` (default: the key at `path`)."""
        try:
            return SCHEMA[name or _schema_name(path)].check(value)
        except Invalid as error:
            self.fail(path, str(error))

    def known_keys(self, path, mapping, allowed):
        for key in mapping:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), [str(a) for a in allowed], n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                # str: a YAML key such as 0 or null is a mapping key, not a list index
                self.fail(path + (str(key),), f"unknown key{hint}; allowed here: {', '.join(allowed)}")

    def missing(self, path):
        key = SCHEMA[_schema_name(path)]
        self.fail(path, f"missing; give {key.rule_text()}: {key.description}")

    def file(self, path, value):
        """The absolute path of a mesh file named in the scene; it must exist."""
        resolved = Path(value).expanduser()
        if not resolved.is_absolute():
            resolved = self.base_dir / resolved
        resolved = resolved.resolve()
        if not resolved.is_file():
            self.fail(path, f"file not found: {resolved}")
        return str(resolved)


# ---- validation -----------------------------------------------------------------------------------

def _value(ctx, raw, path, default_ok=True):
    """The checked value of key `path` in mapping `raw`, or its plain default (None for COMPUTED)."""
    key = SCHEMA[_schema_name(path)]
    name = path[-1]
    if name in raw and raw[name] is not None:
        return ctx.check(path, raw[name])
    if key.default is REQUIRED or not default_ok:
        ctx.missing(path)
    if key.default is COMPUTED:
        return None
    return copy.deepcopy(key.default)


def _container(ctx, raw):
    path = ("container",)
    raw = ctx.check(path, raw)
    if "shape" not in raw or raw["shape"] is None:
        ctx.missing(path + ("shape",))
    shape = ctx.check(path + ("shape",), raw["shape"])
    allowed = container_keys(shape)
    for key in raw:
        if key not in allowed and f"container.{key}" in SCHEMA:
            owners = "/".join(SCHEMA[f"container.{key}"].shapes)
            ctx.fail(path + (key,), f"does not apply to shape '{shape}' (it belongs to {owners}); "
                                    f"keys of a {shape} container: {', '.join(allowed)}")
    ctx.known_keys(path, raw, allowed)
    out = {"shape": shape}
    for name in allowed[1:]:
        key = SCHEMA[f"container.{name}"]
        out[name] = _value(ctx, raw, path + (name,), default_ok=shape not in key.required_for)
    if shape == "mesh":
        out["file"] = ctx.file(path + ("file",), out["file"])
        if out["fluid_side"] == "inside" and out["headroom"] is None:
            out["headroom"] = defaults.headroom(None, "inside")
        # otherwise build_scene sets it once it has read the mesh's height
    if shape == "box":
        if out["headroom"] is None:
            out["headroom"] = defaults.headroom(out["size"][2] + out["wall_thickness"],
                                                "inside" if out["closed"] else "outside")
    if shape == "glass":
        if out["base_thickness"] is None:
            out["base_thickness"] = defaults.base_thickness(out)
        if out["headroom"] is None:
            out["headroom"] = defaults.headroom(out["inner_height"] + out["base_thickness"])
    return out


def _fluid(ctx, raw):
    path = ("fluid",)
    regions = ctx.check(path, raw)
    if not regions:
        ctx.fail(path, "must list at least one region ({box: ...}, {cylinder: ...} or {mesh: ...})")
    out = []
    for index, region in enumerate(regions):
        here = path + (index,)
        if not isinstance(region, dict) or len(region) != 1:
            ctx.fail(here, "each fluid region must be a mapping with exactly one of the keys "
                           f"{', '.join(FLUID_KINDS)}, got {region!r}")
        (kind, body), = region.items()
        ctx.known_keys(here, region, FLUID_KINDS)
        body = ctx.check(here + (kind,), body)
        ctx.known_keys(here + (kind,), body, children(f"fluid.{kind}"))
        values = {name: _value(ctx, body, here + (kind, name)) for name in children(f"fluid.{kind}")}
        if kind == "box":
            if any(hi <= lo for lo, hi in zip(values["min"], values["max"])):
                ctx.fail(here + (kind, "max"), f"must exceed min {values['min']} on every axis, "
                                               f"got {values['max']}")
        elif kind == "cylinder":
            if values["z_max"] <= values["z_min"]:
                ctx.fail(here + (kind, "z_max"), f"must exceed z_min ({values['z_min']:g} m), "
                                                 f"got {values['z_max']:g}")
        elif kind == "mesh":
            values["file"] = ctx.file(here + (kind, "file"), values["file"])
        out.append({kind: values})
    return out


PROBE_KINDS = ("pressure", "elevation")
_PROBE_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def _probes(ctx, raw):
    path = ("probes",)
    items = ctx.check(path, raw)
    out, names = [], set()
    for index, item in enumerate(items):
        here = path + (index,)
        if not isinstance(item, dict):
            ctx.fail(here, f"each probe must be a mapping {{name, pressure: [x, y, z]}} or {{name, "
                           f"elevation: [x, y]}}, got {item!r}")
        ctx.known_keys(here, item, ("name",) + PROBE_KINDS)
        kinds = [kind for kind in PROBE_KINDS if item.get(kind) is not None]
        if len(kinds) != 1:
            ctx.fail(here, f"a probe gives exactly one of {', '.join(PROBE_KINDS)}, got "
                           f"{', '.join(kinds) or 'neither'}")
        if item.get("name") is None:
            ctx.missing(here + ("name",))
        name = ctx.check(here + ("name",), item["name"])
        if not _PROBE_NAME.match(name):
            ctx.fail(here + ("name",), f"must be letters, digits and _ (starting with a letter), got "
                                       f"{name!r}")
        if name in names:
            ctx.fail(here + ("name",), f"probe name {name!r} is given twice; names are unique")
        names.add(name)
        kind = kinds[0]
        out.append({"name": name, kind: ctx.check(here + (kind,), item[kind])})
    return out


# ---- per-solver settings --------------------------------------------------------------------------

def _section(ctx, path, body):
    """The checked per-solver keys of one solvers section (or of the top level's): {key: value},
    groups as {key: {child: value}}; keys left out or null are absent."""
    out = {}
    for key, value in body.items():
        if key not in SOLVER_SETTINGS:
            if key in TOP_LEVEL:
                ctx.fail(path + (key,), "is not a per-solver setting: give it at the top level of the "
                                        f"scene; per-solver keys: {', '.join(SOLVER_SETTINGS)}")
            ctx.known_keys(path, {key: value}, SOLVER_SETTINGS)
        if value is None:
            continue
        if SCHEMA[key].type == "mapping":
            group = ctx.check(path + (key,), value, key)
            ctx.known_keys(path + (key,), group, children(key))
            checked = {child: ctx.check(path + (key, child), item, f"{key}.{child}")
                       for child, item in group.items() if item is not None}
            if checked:
                out[key] = checked
        else:
            out[key] = ctx.check(path + (key,), value, key)
    return out


def _top_level_settings(raw):
    """The per-solver keys given at the top level of `raw`, as a mapping like a solvers section."""
    return {key: raw[key] for key in SOLVER_SETTINGS if key in raw}


def _follow_solver(ctx, raw):
    """(raw with the run's per-solver settings at its top level, {solver: settings} of the others).

    The top level's per-solver keys are the scene's own solver's (its `solver` before overrides). A
    run of another solver drops those that no override set, and takes its own from
    `solvers.<run>`; a section for the scene's own solver wins over the top level. Overrides win
    over both. The settings not used by this run are kept (checked) for the resolved scene."""
    run = _value(ctx, raw, ("solver",))
    own = run if ctx.file_solver is None else ctx.file_solver
    if own != run:
        try:
            own = SCHEMA["solver"].check(own)
        except Invalid as error:
            raise SceneError(ctx.label, "solver", f"the scene file's own solver {error}",
                             line=ctx.lines.get(("solver",))) from None
    given = raw.get("solvers")
    sections = ctx.check(("solvers",), {} if given is None else given)
    ctx.known_keys(("solvers",), sections, SOLVERS)
    sections = {name: _section(ctx, ("solvers", name),
                               ctx.check(("solvers", name), body, f"solvers.{name}"))
                for name, body in sections.items() if body is not None}
    merged = {key: value for key, value in raw.items() if key != "solvers"}
    kept = {name: dict(body) for name, body in sections.items() if name != run}
    if own != run:
        top = _section(ctx, (), _top_level_settings(raw))
        dropped = {}
        for key, value in top.items():
            if isinstance(value, dict):
                left = {child: item for child, item in value.items()
                        if not ctx.is_overridden((key, child))}
                if left:
                    dropped[key] = left
                    merged[key] = {child: item for child, item in merged[key].items()
                                   if child not in left}
            elif not ctx.is_overridden((key,)):
                dropped[key] = value
                del merged[key]
        if dropped:
            kept[own] = {**dropped, **kept.get(own, {})}
    for key, value in sections.get(run, {}).items():
        if isinstance(value, dict):
            group = dict(merged.get(key) or {}) if isinstance(merged.get(key), dict) else {}
            for child, item in value.items():
                if not ctx.is_overridden((key, child)):
                    group[child] = item
                    ctx.aliases[(key, child)] = ("solvers", run, key, child)
            merged[key] = group
        elif not ctx.is_overridden((key,)):
            merged[key] = value
            ctx.aliases[(key,)] = ("solvers", run, key)
    ctx.file_solver = own
    return merged, {name: kept[name] for name in SOLVERS if kept.get(name)}


# the keys of surface_tension that belong to one model only
_TENSION_MODEL_KEYS = {"adhesion": "akinci2013", "threshold": "muller2003"}


def _surface_tension(ctx, raw):
    """The checked surface_tension mapping with its defaults, or None (off) when not set."""
    path = ("surface_tension",)
    if raw is None:
        return None
    group = ctx.check(path, raw)
    keys = children("surface_tension")
    ctx.known_keys(path, group, keys)
    out = {key: _value(ctx, group, path + (key,)) for key in keys}
    for key, model in _TENSION_MODEL_KEYS.items():
        if group.get(key) is not None and out["model"] != model:
            ctx.fail(path + (key,), f"applies to model {model} only (this scene's model is "
                                    f"{out['model']}); leave it out")
    return out


def validate(raw, ctx, stem="scene"):
    """The fully checked scene with defaults filled (except those that need the container's mesh)."""
    if not isinstance(raw, dict):
        ctx.fail((), "a scene must be a mapping of keys (particle_spacing: 0.01, ...), got "
                     f"{type(raw).__name__}")
    ctx.known_keys((), raw, TOP_LEVEL)
    raw, other_solvers = _follow_solver(ctx, raw)
    config = {}
    for name in TOP_LEVEL:
        if name == "solvers":
            config[name] = other_solvers
        elif name == "container":
            config[name] = _container(ctx, raw.get(name) if raw.get(name) is not None else
                                      ctx.missing((name,)))
        elif name == "fluid":
            config[name] = _fluid(ctx, raw.get(name) if raw.get(name) is not None else
                                  ctx.missing((name,)))
        elif name == "probes":
            config[name] = _probes(ctx, raw.get(name) if raw.get(name) is not None else [])
        elif name == "surface_tension":
            config[name] = _surface_tension(ctx, raw.get(name))
        elif name in GROUPS:
            group = ctx.check((name,), raw[name] if raw.get(name) is not None else {})
            keys = children(name)
            ctx.known_keys((name,), group, keys)
            config[name] = {key: _value(ctx, group, (name, key)) for key in keys}
        else:
            config[name] = _value(ctx, raw, (name,))
    spacing = config["particle_spacing"]
    if config["name"] is None:
        config["name"] = defaults.scene_name(stem)
    if config["effective_radius"] is None:
        config["effective_radius"] = defaults.effective_radius(spacing)
    elif config["effective_radius"] <= spacing:
        ctx.fail(("effective_radius",), f"must exceed particle_spacing ({spacing:g} m), "
                                        f"got {config['effective_radius']:g}")
    _solver_defaults(ctx, config)
    if config["solver"] == "dfsph" and config["dfsph"]["relaxation"] is None:
        config["dfsph"]["relaxation"] = defaults.relaxation(config)
    if config["particle_mass"] is None:
        config["particle_mass"] = defaults.particle_mass(config)
    _cell_size(ctx, config)
    return config


def _solver_defaults(ctx, config):
    """The schema's per-solver defaults, the values a solver takes no other of, the keys a setting
    requires, and the rules between keys."""
    solver = config["solver"]
    per_solver = [key for key in SCHEMA.values() if key.per_solver is not None]
    needed = []  # (key, the setting that needs it)
    for key in per_solver:
        if config[key.name] is None:
            config[key.name] = key.per_solver[solver]
        if config[key.name] is REQUIRED:
            config[key.name] = None
            needed.append((key, f"solver {solver}"))
    for key in SCHEMA.values():
        if key.required_when and config.get(key.name) is None:
            other, value = key.required_when
            if config[other] == value:
                needed.append((key, f"{other} {value_text(value)}"))
    if needed:
        _refuse_missing(ctx, solver, needed)
    for key in per_solver:
        if solver in key.fixed_for and config[key.name] != key.per_solver[solver]:
            others = " and ".join(s for s in SOLVERS if s not in key.fixed_for)
            ctx.fail((key.name,), f"solver {solver} takes only {key.per_solver[solver]!r} here "
                                  f"({others} take the others), got {config[key.name]!r}")
    # figures: docs/scene_design.md, "boundary: dfsph refuses collision"
    if solver in ("dfsph", "pbf") and config["boundary"] == "collision":
        ctx.fail(("boundary",), f"solver {solver} needs wall particles: 'particles' (its default) or "
                                "'akinci'; with the seed's collision rule alone its pressure solve "
                                "does not see the walls and the fluid leaks through the floor, got "
                                "'collision'")
    if solver in ("dfsph", "pbf") and \
            config[solver]["min_iterations"] > config[solver]["max_iterations"]:
        ctx.fail((solver, "min_iterations"), f"must not exceed {solver}.max_iterations "
                                             f"({config[solver]['max_iterations']}), got "
                                             f"{config[solver]['min_iterations']}")
    if config["time_step_min"] > config["time_step_max"]:
        ctx.fail(("time_step_min",), f"must not exceed time_step_max ({config['time_step_max']:g} "
                                     f"s), got {config['time_step_min']:g}")
    tension = config["surface_tension"]
    if tension is not None and tension["adhesion"] > 0.0 and config["boundary"] == "collision":
        ctx.fail(("surface_tension", "adhesion"),
                 f"needs wall particles to adhere to (boundary particles or akinci; solver "
                 f"{solver} with boundary collision has none): use 0, or another boundary, got "
                 f"{tension['adhesion']:g}")
    # figures: docs/surface_tension.md, "muller2003's colour field holds a drop only in its own solver"
    if tension is not None and tension["model"] == "muller2003" and solver != "muller2003":
        ctx.fail(("surface_tension", "model"),
                 f"muller2003 (the colour-field force) applies to solver muller2003 only (this "
                 f"scene's solver is {solver}): it is no pair force, so it conserves no momentum, "
                 f"and without the seed model's soft pressure and high viscosity its noise at the "
                 f"surface heats a free drop until it breaks up; use akinci2013")
    if config["density_diffusion"] > 0.0 and solver != "wcsph":
        ctx.fail(("density_diffusion",), f"applies to solver wcsph only (this scene's solver is "
                                         f"{solver}); use 0")


def _refuse_missing(ctx, solver, needed):
    """The error for keys the run's settings need and nothing gives, naming all of them; where the
    scene was written for another solver, it says where that solver's settings go."""
    key, why = needed[0]
    others = [other.name for other, _ in needed[1:]]
    also = f" (and {', '.join(others)})" if others else ""
    reason = f"missing; {why} needs it{also}: give {key.rule_text()}: {key.description}"
    if ctx.file_solver is not None and ctx.file_solver != solver:
        keys = ", ".join([key.name] + others)
        reason += (f" This scene's per-solver keys are for its own solver {ctx.file_solver}: give "
                   f"{solver}'s ({keys}) under solvers.{solver} in the scene, or as overrides.")
        if not ctx.is_overridden((key.name,)):  # no line: the file's line holds the other solver's
            raise SceneError(ctx.label, key.name, reason)
    ctx.fail((key.name,), reason)


def _cell_size(ctx, config):
    """Default container.sdf_cell_size, and a check that it resolves the walls."""
    container = config["container"]
    walls = [(name, container.get(name)) for name in ("wall_thickness", "base_thickness")
             if container.get(name) is not None]
    cell = container["sdf_cell_size"]
    if cell is None:
        container["sdf_cell_size"] = defaults.sdf_cell_size(
            config["particle_spacing"], [thickness for _, thickness in walls])
        return
    for name, thickness in walls:
        if cell >= thickness:
            ctx.fail(("container", "sdf_cell_size"),
                     f"must be smaller than container.{name} ({thickness:g} m), or the field "
                     f"cannot resolve the wall and fluid leaks through it; got {cell:g}")


# ---- overrides and sources ------------------------------------------------------------------------

def set_dotted(mapping, dotted, value, source="<overrides>"):
    """Set the dotted key `dotted` ('container.headroom', 'fluid[0].mesh.file', 'fluid.0.box.max')
    in `mapping` (changed in place) to `value` made plain Python; its path as a tuple. Missing
    mappings on the way are created; a list item must exist. SceneError (`source`, the key) when
    the path does not fit the mapping."""
    path = _parse_dotted(dotted)
    if not path:
        raise SceneError(source, str(dotted), "empty key")
    if isinstance(path[0], int):
        raise SceneError(source, str(dotted), "must start with a scene key (particle_spacing, "
                                              "fluid[0].box.max, ...), not a list index")
    node = mapping
    for depth, part in enumerate(path[:-1]):
        shown = _shown_key(path[:depth + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise SceneError(source, str(dotted),
                                 f"'{shown}' is not an item of a list in this scene")
            node = node[part]
        else:
            if not isinstance(node, dict):
                raise SceneError(source, str(dotted),
                                 f"'{shown}' lies inside a value that is not a mapping")
            if not isinstance(node.get(part), (dict, list)):
                node[part] = {}
            node = node[part]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise SceneError(source, str(dotted), "no such list item")
    elif not isinstance(node, dict):
        raise SceneError(source, str(dotted), "lies inside a value that is not a mapping")
    node[last] = _plain(value)
    return path


def apply_overrides(raw, overrides, label):
    """Set dotted keys (`{'container.headroom': 0.1}`) in `raw` (changed in place); their paths."""
    if overrides is not None and not isinstance(overrides, dict):
        raise SceneError(f"{label} (overrides)", None, "overrides must be a mapping of dotted keys "
                                                       f"to values, got {type(overrides).__name__}")
    return {set_dotted(raw, dotted, value, f"{label} (overrides)")
            for dotted, value in (overrides or {}).items()}


class Loaded:
    """A checked scene and where it came from (for errors raised while building it)."""

    def __init__(self, config, path, ctx):
        self.config = config
        self.path = path
        self.ctx = ctx


def resolve(source, overrides=None):
    """`Loaded` for a preset name, a YAML path or a mapping (a scene already parsed; any other
    object is taken as a parsed document too, and refused as one that is not a mapping)."""
    if not isinstance(source, (str, os.PathLike)):
        raw = copy.deepcopy(_plain(source))
        path = None
        label = "<scene>"
        lines = {}
        base_dir = Path.cwd()
        stem = "scene"
    else:
        text = os.fspath(source)
        if _is_preset_name(text):
            path = presets_dir() / f"{text}.yaml"
            if not path.is_file():
                names = list_presets()
                close = difflib.get_close_matches(text, names, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise SceneError(text, None, f"unknown scene preset '{text}'{hint}; presets: "
                                             f"{', '.join(names)}; or give the path of a .yaml file")
        else:
            path = Path(text)
            if not path.is_file():
                raise SceneError(_shown_path(path), None, "scene file not found")
        label = _shown_path(path)
        raw, lines = read_yaml(path, label)
        base_dir = path.resolve().parent
        stem = path.stem
    file_solver = raw.get("solver") if isinstance(raw, dict) else None
    if file_solver is None:
        file_solver = SCHEMA["solver"].default
    overridden = apply_overrides(raw, overrides, label) if isinstance(raw, dict) else set()
    ctx = Context(label, lines, base_dir, overridden, file_solver)
    return Loaded(validate(raw, ctx, stem), path, ctx)


def load_scene(source, overrides=None):
    """The checked scene as a plain dict with every key present and defaults filled.

    `source`: a preset name ('tank' -> config/scenes/tank.yaml), a path to a YAML file, or a mapping.
    `overrides`: {dotted key: value} applied on top ('particle_spacing', 'container.headroom',
    'fluid[0].box.max'). For a mesh container, `container.headroom` stays None until `build_scene`
    has read the mesh (its default depends on the mesh's height)."""
    return resolve(source, overrides).config


