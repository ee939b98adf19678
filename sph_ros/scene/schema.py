"""Every scene key in one table: name, type, default, allowed range or choices, unit, description.

Validation errors (`sph_ros.scene.loader`) and ROS parameter descriptors are both made from `SCHEMA`.
Nested keys are dotted (`container.wall_thickness`); the keys of one fluid region are dotted under
its kind (`fluid.box.min`), and an error names the region by its index (`fluid[0].box.min`).

A key's `default` is `REQUIRED` (the scene must give it), a value, or `COMPUTED` (derived from other
keys when absent; `default_text` says how).
"""
import dataclasses
import math
from typing import Any

# The solvers a scene may ask for; adding one is adding its name here (and its module in core/solvers).
SOLVERS = ("muller2003",)

CONTAINER_SHAPES = ("box", "glass", "mesh")
FLUID_KINDS = ("box", "cylinder", "mesh")
TERMS = ("pressure", "viscosity", "gravity")


class _Marker:
    def __init__(self, name):
        self.name = name

    def __repr__(self):
        return self.name


REQUIRED = _Marker("REQUIRED")
COMPUTED = _Marker("COMPUTED")

# value types: what a YAML value must be
TYPES = {
    "str": "a string",
    "path": "a file path (string)",
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "vec2": "a list of 2 numbers [x, y]",
    "vec3": "a list of 3 numbers [x, y, z]",
    "scale": "a number or a list of 3 numbers [sx, sy, sz]",
    "mapping": "a mapping",
    "list": "a list",
}


class Invalid(ValueError):
    """A value that breaks its key's rule; the text says what is allowed and what was given."""


def _shown(value):
    """How a wrong value is quoted back in an error message."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if value is None:
        return "nothing (null)"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    return repr(value)


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True)
class Key:
    """One scene key. `minimum`/`maximum` bound numbers (each element for vectors); `exclusive_*` make
    the bound strict. `shapes`: the container shapes the key belongs to (container keys only), and
    `required_for`: the shapes for which it has no default."""

    name: str
    type: str
    default: Any = REQUIRED
    minimum: float = None
    maximum: float = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    choices: tuple = ()
    unit: str = ""
    description: str = ""
    default_text: str = ""
    shapes: tuple = ()
    required_for: tuple = ()

    @property
    def required(self):
        return self.default is REQUIRED

    def range_text(self):
        """The allowed values in words, e.g. '> 0', 'in [0, 1]', "one of 'box', 'glass'"."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        lo, hi = self.minimum, self.maximum
        if lo is not None and hi is not None:
            return (f"in {'(' if self.exclusive_minimum else '['}{lo:g}, "
                    f"{hi:g}{')' if self.exclusive_maximum else ']'}")
        if lo is not None:
            return f"{'>' if self.exclusive_minimum else '>='} {lo:g}"
        if hi is not None:
            return f"{'<' if self.exclusive_maximum else '<='} {hi:g}"
        return ""

    def rule_text(self):
        """Type, range and unit together, e.g. 'a number > 0 (m)'."""
        text = TYPES[self.type]
        if self.choices:
            text = self.range_text()
        elif self.range_text():
            text += " " + self.range_text()
        return text + (f" ({self.unit})" if self.unit else "")

    def default_words(self):
        shapes = f" for shape {'/'.join(self.required_for)}" if self.required_for else ""
        if self.default is REQUIRED:
            return "required" + shapes
        if self.default is COMPUTED or self.default_text:
            text = "default " + (self.default_text or "computed")
        else:
            text = f"default {_yaml_text(self.default)}"
        return f"required{shapes}, {text}" if shapes else text

    def _check_range(self, x, got):
        unit = f" ({self.unit})" if self.unit else ""
        lo, hi = self.minimum, self.maximum
        below = lo is not None and (x <= lo if self.exclusive_minimum else x < lo)
        above = hi is not None and (x >= hi if self.exclusive_maximum else x > hi)
        if below or above:
            raise Invalid(f"must be {self.range_text()}{unit}, got {got}")

    def _scalar(self, value):
        unit = f" ({self.unit})" if self.unit else ""
        if not _number(value):
            raise Invalid(f"must be a number{unit}, got {_shown(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise Invalid(f"must be a finite number{unit}, got {value!r}")
        self._check_range(x, f"{value!r}")
        return x

    def check(self, value):
        """The value normalised (floats as float, vectors as lists of float); raises `Invalid`."""
        unit = f" ({self.unit})" if self.unit else ""
        kind = self.type
        if kind in ("str", "path"):
            if not isinstance(value, str) or not value:
                raise Invalid(f"must be {self.rule_text()}, got {_shown(value)}")
            if self.choices and value not in self.choices:
                raise Invalid(f"must be {self.range_text()}, got {value!r}")
            return value
        if kind == "bool":
            if not isinstance(value, bool):
                raise Invalid(f"must be true or false, got {_shown(value)}")
            return value
        if kind == "int":
            if not _number(value) or not float(value).is_integer():
                raise Invalid(f"must be an integer{unit}, got {_shown(value)}")
            self._check_range(float(value), f"{value!r}")
            return int(value)
        if kind == "float":
            return self._scalar(value)
        if kind in ("vec2", "vec3", "scale"):
            n = 2 if kind == "vec2" else 3
            if kind == "scale" and _number(value):
                return self._scalar(value)
            if not isinstance(value, (list, tuple)) or len(value) != n:
                raise Invalid(f"must be {self.rule_text()}, got {_shown(value)}")
            out = []
            for item in value:
                if not _number(item) or not math.isfinite(float(item)):
                    raise Invalid(f"must be {self.rule_text()}, got {list(value)!r}")
                self._check_range(float(item), f"{list(value)!r}")
                out.append(float(item))
            return out
        if kind == "mapping":
            if not isinstance(value, dict):
                raise Invalid(f"must be a mapping of keys, got {_shown(value)}")
            return value
        if kind == "list":
            if not isinstance(value, list):
                raise Invalid(f"must be a list, got {_shown(value)}")
            return value
        raise AssertionError(f"unknown type {kind!r} in the schema")


def _yaml_text(value):
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


_ALL = (
    Key("name", "str", COMPUTED, default_text="the scene file's name",
        description="Name of the scene, shown in logs and stored with recordings."),
    # --- the container ---------------------------------------------------------------------------
    Key("container", "mapping",
        description="The vessel, in the container frame (z up, metres, REP 103)."),
    Key("container.shape", "str", choices=CONTAINER_SHAPES,
        description="box: open-top box tank; glass: drinking glass (open-top cylindrical cup); "
                    "mesh: a closed triangle mesh file."),
    Key("container.size", "vec3", minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("box",), required_for=("box",),
        description="Inner size [lx, ly, lz] of the box tank: the cavity spans x in [-lx/2, lx/2], "
                    "y in [-ly/2, ly/2], z in [0, lz] (inner floor at z = 0)."),
    Key("container.wall_thickness", "float", None, minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("box", "glass", "mesh"), required_for=("box", "glass"),
        default_text="none (mesh: the thinnest wall, if known, to size the default sdf_cell_size)",
        description="Thickness of the side walls (and of the box's floor). For a mesh it is only a "
                    "hint for the default sdf_cell_size."),
    Key("container.inner_radius", "float", minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("glass",), required_for=("glass",),
        description="Inner radius of the glass (of the circle through the inner polygon's corners)."),
    Key("container.inner_height", "float", minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("glass",), required_for=("glass",),
        description="Inner height of the glass: the cavity spans z in [0, inner_height]."),
    Key("container.base_thickness", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("glass",), default_text="container.wall_thickness",
        description="Thickness of the glass's base, which occupies z in [-base_thickness, 0]."),
    Key("container.sections", "int", 48, minimum=8, shapes=("glass",),
        description="Number of facets around the glass."),
    Key("container.file", "path", shapes=("mesh",), required_for=("mesh",),
        description="Closed (watertight) triangle mesh, STL/OBJ/PLY; a relative path is resolved "
                    "against the scene file's folder."),
    Key("container.scale", "scale", 1.0, minimum=0.0, exclusive_minimum=True, shapes=("mesh",),
        description="Scale applied to the mesh file's coordinates (one factor or [sx, sy, sz]), "
                    "before the translation; use it to convert the file's units to metres."),
    Key("container.translation", "vec3", [0.0, 0.0, 0.0], unit="m", shapes=("mesh",),
        description="Translation applied to the mesh after scaling."),
    Key("container.fluid_side", "str", "outside", choices=("outside", "inside"), shapes=("mesh",),
        description="outside: the mesh is the vessel's material and the fluid lives outside it, in "
                    "its cavity (an open vessel); inside: the mesh encloses the fluid domain."),
    Key("container.headroom", "float", COMPUTED, minimum=0.0, unit="m",
        shapes=CONTAINER_SHAPES,
        default_text="0.5 x the container's height (0 for fluid_side inside)",
        description="Height of the space above the container kept in the distance field; fluid "
                    "above it meets the field's top, which acts as a wall."),
    Key("container.sdf_cell_size", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=CONTAINER_SHAPES,
        default_text="min(particle_spacing / 2, wall_thickness / 2)",
        description="Cell size of the container's signed distance field. Must resolve the thinnest "
                    "wall (be smaller than the wall thickness), or fluid leaks through the walls."),
    # --- the fluid ---------------------------------------------------------------------------------
    Key("fluid", "list",
        description="Non-empty list of fluid regions, each {box: ...}, {cylinder: ...} or "
                    "{mesh: ...}, filled with a cubic lattice of pitch particle_spacing, clipped "
                    "to the container's interior; overlaps are filled once."),
    Key("fluid.box", "mapping", description="An axis-aligned box region."),
    Key("fluid.box.min", "vec3", unit="m", description="Lower corner [x, y, z] of the box."),
    Key("fluid.box.max", "vec3", unit="m", description="Upper corner [x, y, z] of the box."),
    Key("fluid.cylinder", "mapping", description="A vertical cylinder region."),
    Key("fluid.cylinder.center", "vec2", unit="m", description="Axis position [x, y]."),
    Key("fluid.cylinder.radius", "float", minimum=0.0, exclusive_minimum=True, unit="m",
        description="Radius of the cylinder."),
    Key("fluid.cylinder.z_min", "float", unit="m", description="Bottom of the cylinder."),
    Key("fluid.cylinder.z_max", "float", unit="m", description="Top of the cylinder."),
    Key("fluid.mesh", "mapping", description="The volume enclosed by a closed mesh file."),
    Key("fluid.mesh.file", "path",
        description="Closed (watertight) mesh file, STL/OBJ/PLY, relative to the scene file's folder."),
    Key("fluid.mesh.scale", "scale", 1.0, minimum=0.0, exclusive_minimum=True,
        description="Scale applied to the mesh (one factor or [sx, sy, sz]), before the translation."),
    Key("fluid.mesh.translation", "vec3", [0.0, 0.0, 0.0], unit="m",
        description="Translation applied to the mesh after scaling."),
    # --- the fluid's model (Müller et al. 2003, as in the seed) --------------------------------------
    Key("particle_spacing", "float", minimum=0.0, exclusive_minimum=True, unit="m",
        description="Pitch of the initial particle lattice."),
    Key("rest_density", "float", 1000.0, minimum=0.0, exclusive_minimum=True, unit="kg/m^3",
        description="Rest density rho_0 of the fluid."),
    Key("gas_constant", "float", minimum=0.0, exclusive_minimum=True, unit="m^2/s^2",
        description="The seed's C in p = C (rho - rho_0)."),
    Key("viscosity", "float", minimum=0.0, unit="m^2/s",
        description="Kinematic viscosity nu of the viscosity term."),
    Key("effective_radius", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m",
        default_text="2 x particle_spacing",
        description="Kernel support radius h (the seed's R_eff); must exceed particle_spacing."),
    Key("particle_mass", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="kg",
        default_text="rest_density x particle_spacing^3",
        description="Mass of one particle."),
    Key("time_step", "float", minimum=0.0, exclusive_minimum=True, unit="s",
        description="Time step dt of the symplectic Euler integration."),
    Key("gravity", "vec3", [0.0, 0.0, -9.81], unit="m/s^2",
        description="Initial gravity vector [gx, gy, gz] in the container frame."),
    Key("restitution", "float", 0.0, minimum=0.0, maximum=1.0,
        description="Wall restitution e_wall of the seed's wall rule (0: no bounce)."),
    Key("friction", "float", 0.0, minimum=0.0, maximum=1.0,
        description="Wall friction mu_fric of the seed's wall rule (0: free slip)."),
    Key("clamp_negative_pressure", "bool", False,
        description="Clamp negative pressure to 0 (off by default, so the seed's model is reproduced)."),
    Key("pressure_gradient", "str", "muller2003", choices=("muller2003", "monaghan"),
        description="Pressure force form: 'muller2003' is the seed's (p_i+p_j)/(2 rho_i rho_j) grad W "
                    "(Müller 2003 eq. 10), which is grad p/(2 rho) in the bulk, so a resting column "
                    "holds twice rho g H; 'monaghan' is (p_i/rho_i^2 + p_j/rho_j^2) grad W "
                    "(Monaghan 1992), which is grad p/rho."),
    Key("terms", "mapping", COMPUTED, default_text="all true",
        description="Which terms of the model are computed."),
    Key("terms.pressure", "bool", True, description="Compute the pressure term."),
    Key("terms.viscosity", "bool", True, description="Compute the viscosity term."),
    Key("terms.gravity", "bool", True, description="Apply gravity."),
    Key("max_particles", "int", 2_000_000, minimum=1,
        description="Largest particle count the scene may make; more is an error."),
    Key("solver", "str", "muller2003", choices=SOLVERS, description="The solver that steps the fluid."),
)

SCHEMA = {key.name: key for key in _ALL}

TOP_LEVEL = tuple(name for name in SCHEMA if "." not in name)


def children(prefix):
    """Names (last part) of the keys directly under `prefix`, in table order."""
    depth = prefix.count(".") + 1
    return tuple(name.split(".")[-1] for name in SCHEMA
                 if name.startswith(prefix + ".") and name.count(".") == depth)


def container_keys(shape):
    """The container keys that belong to `shape` (last part of the name)."""
    return ("shape",) + tuple(name.split(".")[-1] for name, key in SCHEMA.items()
                              if name.startswith("container.") and shape in key.shapes)


def describe(name):
    """One line for the key `name`: description, then type, range, unit and default."""
    key = SCHEMA[name]
    return f"{key.name}: {key.description} [{key.rule_text()}; {key.default_words()}]"
