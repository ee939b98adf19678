"""Every scene key in one table: name, type, default, allowed range or choices, unit, description.

Validation errors (`sph_ros.scene.loader`), ROS parameter descriptors (`sph_ros.nodes.parameters`,
whose own node parameters are Keys too) and the key reference `docs/scene_keys.md` (`markdown()`) are
all made from `SCHEMA`. Nested keys are dotted (`container.wall_thickness`); the keys of one fluid
region are dotted under its kind (`fluid.box.min`), and an error names the region by its index
(`fluid[0].box.min`).

A key's `default` is `REQUIRED` (the scene must give it), a value, or `COMPUTED`: then either one
value per solver (`per_solver`) or a formula of other keys (`formula`, a function of
`scene/defaults.py`). The words for a default are generated from these, never written twice.
"""
import dataclasses
import math
from typing import Any, Callable

from ..core.surface_tension import MODELS as SURFACE_TENSION_MODEL_NAMES
from . import defaults

# The solvers a scene may ask for; adding one is adding its name here (and its module in core/solvers).
SOLVERS = ("muller2003", "wcsph", "dfsph", "pbf")
# Kernel sets (core/kernels.py): muller2003 = poly6 density + spiky gradient (the seed's).
KERNELS = ("muller2003", "cubic_spline", "wendland_c2")
# Boundary methods (core/boundary.py): the seed's collision rule alone, or boundary particles too.
BOUNDARY_METHODS = ("collision", "particles", "akinci")

CONTAINER_SHAPES = ("box", "glass", "mesh")
FLUID_KINDS = ("box", "cylinder", "mesh")
# Surface tension models (core/surface_tension.py), scene key surface_tension.model.
SURFACE_TENSION_MODELS = SURFACE_TENSION_MODEL_NAMES
# Mappings of plain keys (dotted under their name), every child with its own default.
GROUPS = ("terms", "dfsph", "pbf")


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

FRAME_RULE = "a frame id: non-empty, no spaces, no leading '/'"


class Invalid(ValueError):
    """A value that breaks its key's rule. `expected`: what is allowed ('> 0 (m)'), `got`: the
    value as quoted back, `why`: the fault in a few words ('is below the minimum', 'is a string');
    the text is 'must be <expected>, got <got>'."""

    def __init__(self, expected, got, why):
        self.expected = expected
        self.got = got
        self.why = why
        super().__init__(f"must be {expected}, got {got}")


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


def _is_a(value):
    """The type of a wrong value in ROS's words: 'is a string', 'is an integer', 'is a double'."""
    if isinstance(value, (list, tuple)):
        return "is a list"
    name = {bool: "bool", int: "integer", float: "double", str: "string", dict: "mapping",
            type(None): "null"}.get(type(value), type(value).__name__)
    return f"is {'an' if name[0] in 'aeiou' else 'a'} {name}"


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_frame_id(value):
    return bool(value) and not value.startswith("/") and not any(c.isspace() for c in value)


@dataclasses.dataclass(frozen=True)
class Key:
    """One scene key (or node parameter). `minimum`/`maximum` bound numbers (each element for
    vectors); `exclusive_*` make the bound strict. A `COMPUTED` default is `per_solver` ({solver:
    value}; `fixed_for`: the solvers that take only that value) or a `formula` (scene/defaults.py).
    `required_when`: (top-level key, value) for which a key without default must be given.
    `shapes`: the container shapes the key belongs to (container keys only), and `required_for`: the
    shapes for which it has no default. `frame_name`: the string must be a ROS frame id;
    `empty_ok`: a string may be empty. `follows_solver`: a per-solver setting (the numerical
    method's, not the fluid's or the container's): a scene's top-level value of it is for the
    scene's own `solver`, and `solvers.<name>` gives it for another solver (loader.py)."""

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
    per_solver: dict = None
    fixed_for: tuple = ()
    formula: Callable = None
    required_when: tuple = ()
    shapes: tuple = ()
    required_for: tuple = ()
    frame_name: bool = False
    empty_ok: bool = False
    follows_solver: bool = False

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
        if self.frame_name:
            text += f" ({FRAME_RULE})"
        elif self.empty_ok:
            text += " (may be empty)"
        return text + (f" ({self.unit})" if self.unit else "")

    def default_words(self):
        """The default in words, generated from the default itself ('default 0.2', 'default 0 for
        muller2003, 0.1 for wcsph and dfsph', 'required for shape box/glass, ...')."""
        shapes = f" for shape {'/'.join(self.required_for)}" if self.required_for else ""
        if self.default is REQUIRED:
            return "required" + shapes
        if self.required_when:
            other, value = self.required_when
            text = f"required when {other} is {value_text(value)}"
        elif self.per_solver is not None:
            text = "default " + self._per_solver_words()
        elif self.formula is not None:
            text = "default " + self.formula.words
        elif self.default is COMPUTED and self.type == "mapping":
            text = "default: every key below at its default"
        else:
            text = f"default {value_text(self.default)}"
        return f"required{shapes}, {text}" if shapes else text

    def _per_solver_words(self):
        solvers_of = {}  # value's words -> the solvers with that value, in SOLVERS order
        for solver in SOLVERS:
            if self.per_solver[solver] is not REQUIRED:
                solvers_of.setdefault(value_text(self.per_solver[solver]), []).append(solver)
        text = ", ".join(f"{value} for {' and '.join(solvers)}" for value, solvers in solvers_of.items())
        required = [solver for solver in SOLVERS if self.per_solver[solver] is REQUIRED]
        if required:
            text += f"; required for {' and '.join(required)}"
        if self.fixed_for:
            text += f" ({' and '.join(self.fixed_for)} takes no other value)"
        return text

    def _check_range(self, x, got):
        unit = f" ({self.unit})" if self.unit else ""
        lo, hi = self.minimum, self.maximum
        below = lo is not None and (x <= lo if self.exclusive_minimum else x < lo)
        above = hi is not None and (x >= hi if self.exclusive_maximum else x > hi)
        if below or above:
            raise Invalid(f"{self.range_text()}{unit}", got,
                          "is below the minimum" if below else "is above the maximum")

    def _scalar(self, value):
        unit = f" ({self.unit})" if self.unit else ""
        if not _number(value):
            raise Invalid(f"a number{unit}", _shown(value), _is_a(value))
        x = float(value)
        if not math.isfinite(x):
            raise Invalid(f"a finite number{unit}", f"{value!r}", "is not finite")
        self._check_range(x, f"{value!r}")
        return x

    def check(self, value):
        """The value normalised (floats as float, vectors as lists of float); raises `Invalid`."""
        unit = f" ({self.unit})" if self.unit else ""
        kind = self.type
        if kind in ("str", "path"):
            if not isinstance(value, str):
                raise Invalid(self.rule_text(), _shown(value), _is_a(value))
            if self.frame_name and not _is_frame_id(value):
                raise Invalid(FRAME_RULE, f"{value!r}", "is not a valid frame id")
            if not value and not self.empty_ok:
                raise Invalid(self.rule_text(), _shown(value), "is empty")
            if self.choices and value not in self.choices:
                raise Invalid(self.range_text(), f"{value!r}", "is not a choice")
            return value
        if kind == "bool":
            if not isinstance(value, bool):
                raise Invalid("true or false", _shown(value), _is_a(value))
            return value
        if kind == "int":
            if not _number(value) or not float(value).is_integer():
                raise Invalid(f"an integer{unit}", _shown(value),
                              "is not a whole number" if _number(value) else _is_a(value))
            self._check_range(float(value), f"{value!r}")
            return int(value)
        if kind == "float":
            return self._scalar(value)
        if kind in ("vec2", "vec3", "scale"):
            n = 2 if kind == "vec2" else 3
            if kind == "scale" and _number(value):
                return self._scalar(value)
            if not isinstance(value, (list, tuple)) or len(value) != n:
                raise Invalid(self.rule_text(), _shown(value), f"is not a list of {n} numbers")
            out = []
            for item in value:
                if not _number(item) or not math.isfinite(float(item)):
                    raise Invalid(self.rule_text(), f"{list(value)!r}",
                                  f"is not a list of {n} finite numbers")
                self._check_range(float(item), f"{list(value)!r}")
                out.append(float(item))
            return out
        if kind == "mapping":
            if not isinstance(value, dict):
                raise Invalid("a mapping of keys", _shown(value), _is_a(value))
            return value
        if kind == "list":
            if not isinstance(value, list):
                raise Invalid("a list", _shown(value), _is_a(value))
            return value
        raise AssertionError(f"unknown type {kind!r} in the schema")


def value_text(value):
    """A value as a scene file writes it (false, 0.1, muller2003; 'not set' for none)."""
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "not set"
    if value == "":
        return '""'
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


_ALL = (
    Key("name", "str", COMPUTED, formula=defaults.scene_name,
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
    Key("container.closed", "bool", False, shapes=("box",),
        description="true: a lid closes the box at z = lz, so nothing can leave it (flips, rolls); "
                    "its walls are then solid all round (the distance field's fluid side is the "
                    "cavity alone, as for a mesh with fluid_side inside) and there is no headroom."),
    Key("container.wall_thickness", "float", None, minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("box", "glass", "mesh"), required_for=("box", "glass"),
        description="Thickness of the side walls (and of the box's floor). For a mesh, and for a "
                    "closed box, it is only a hint for the default sdf_cell_size."),
    Key("container.inner_radius", "float", minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("glass",), required_for=("glass",),
        description="Inner radius of the glass (of the circle through the inner polygon's corners)."),
    Key("container.inner_height", "float", minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("glass",), required_for=("glass",),
        description="Inner height of the glass: the cavity spans z in [0, inner_height]."),
    Key("container.base_thickness", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=("glass",), formula=defaults.base_thickness,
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
        shapes=CONTAINER_SHAPES, formula=defaults.headroom,
        description="Height of the space above an open container kept in the distance field, "
                    "where liquid thrown up over the opening can fall back in; liquid that leaves "
                    "the opening's column above the rim, or rises past this height, leaves the "
                    "run (counted as spilled)."),
    Key("container.sdf_cell_size", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m",
        shapes=CONTAINER_SHAPES, formula=defaults.sdf_cell_size,
        description="Cell size of the container's signed distance field. Must resolve the thinnest "
                    "wall (be smaller than the wall thickness), or fluid leaks through the walls."),
    # --- the fluid ---------------------------------------------------------------------------------
    Key("fluid", "list",
        description="Non-empty list of fluid regions, each {box: ...}, {cylinder: ...} or "
                    "{mesh: ...}, filled with a cubic lattice of pitch particle_spacing, clipped "
                    "to the container's interior (points within particle_spacing/2 of a wall "
                    "dropped); overlaps are filled once, and a region that overlaps another or "
                    "crosses a wall is built with a SceneWarning giving the counts."),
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
    Key("gas_constant", "float", None, minimum=0.0, exclusive_minimum=True, unit="m^2/s^2",
        required_when=("solver", "muller2003"),
        follows_solver=True, description="The seed's C in p = C (rho - rho_0) (solver muller2003)."),
    Key("viscosity", "float", COMPUTED, minimum=0.0, unit="m^2/s",
        per_solver={"muller2003": REQUIRED, "wcsph": 0.0, "dfsph": 0.0, "pbf": 0.0},
        fixed_for=("pbf",), follows_solver=True,
        description="Kinematic viscosity nu of the viscosity term. wcsph and dfsph need none to be "
                    "calm (their artificial viscosity damps them); the seed's model has no other "
                    "damping, so a muller2003 scene gives one; pbf's viscosity is its XSPH term "
                    "(pbf.xsph)."),
    Key("surface_tension", "mapping", None,
        description="Surface tension, off when not set (then not computed at all): {model, "
                    "coefficient} and the model's own keys below. akinci2013 works with every "
                    "solver, muller2003 with solver muller2003 only; the accurate solvers add it to "
                    "their non-pressure forces, pbf as a velocity kick after its position solve (as "
                    "its vorticity confinement). Figures: docs/surface_tension.md."),
    Key("surface_tension.model", "str", choices=SURFACE_TENSION_MODELS,
        description="muller2003: the colour-field force of Müller et al. 2003 (Sec. 4.4, eqs. "
                    "15-19), sigma kappa n where |n| exceeds the threshold, for reproducing the "
                    "seed (solver muller2003 only: it is no pair force, and with the other solvers "
                    "a free drop under it does not settle); akinci2013: the cohesion and curvature "
                    "forces of Akinci, Akinci & Teschner 2013 (eqs. 1-5) with wall adhesion (eq. "
                    "6), its coefficient gamma set from sigma by the cohesion's flat-interface "
                    "tension in the continuum limit (the tension a drop shows differs: "
                    "docs/surface_tension.md)."),
    Key("surface_tension.coefficient", "float", minimum=0.0, exclusive_minimum=True, unit="N/m",
        description="Surface tension sigma (water against air at 20 C: 0.0728 N/m)."),
    Key("surface_tension.adhesion", "float", 0.0, minimum=0.0,
        description="akinci2013 only: the wall adhesion coefficient beta of eq. 6 as a multiple of "
                    "the cohesion coefficient gamma (0: none). Needs wall particles (boundary "
                    "particles or akinci)."),
    Key("surface_tension.threshold", "float", 0.32, minimum=0.0,
        description="muller2003 only: the threshold l on the colour field's gradient |n| below "
                    "which no force acts, as l h (dimensionless; the default is Kelager 2006's l "
                    "at his h, an implementation of the paper)."),
    Key("effective_radius", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m",
        formula=defaults.effective_radius,
        description="Kernel support radius h (the seed's R_eff); must exceed particle_spacing."),
    Key("particle_mass", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="kg",
        formula=defaults.particle_mass,
        description="Mass of one particle."),
    Key("time_step", "float", None, minimum=0.0, exclusive_minimum=True, unit="s",
        required_when=("adaptive_time_step", False),
        follows_solver=True, description="Fixed time step dt of the symplectic Euler integration (when "
                    "adaptive_time_step is false)."),
    Key("gravity", "vec3", [0.0, 0.0, -9.81], unit="m/s^2",
        description="Initial gravity vector [gx, gy, gz] in the container frame."),
    Key("probes", "list", [],
        description="Measurement points published with the cloud (liquid/probes), as sloshing "
                    "studies use them: each {name, pressure: [x, y, z]} (the liquid's pressure at a "
                    "point on a wall or in the liquid, averaged over the kernel support around it) "
                    "or {name, elevation: [x, y]} (the height of the free surface on the vertical "
                    "line through [x, y])."),
    Key("probes.name", "str", description="The probe's name: letters, digits and _, unique."),
    Key("probes.pressure", "vec3", unit="m",
        description="Point [x, y, z] of a pressure probe (Pa), container frame."),
    Key("probes.elevation", "vec2", unit="m",
        description="Line [x, y] of an elevation probe: the free surface's height z (m) there."),
    Key("rotating_frame", "bool", True,
        description="Apply the Euler, centrifugal and Coriolis accelerations of a turning container "
                    "(from the IMU's angular velocity or the container_pose input); false keeps "
                    "only the body force, to show what the terms do. Nothing is computed while the "
                    "container does not turn."),
    Key("restitution", "float", 0.0, minimum=0.0, maximum=1.0,
        description="Wall restitution e_wall of the seed's wall rule (0: no bounce)."),
    Key("friction", "float", 0.0, minimum=0.0, maximum=1.0,
        description="Wall friction mu_fric of the seed's wall rule (0: free slip)."),
    Key("clamp_negative_pressure", "bool", False,
        follows_solver=True, description="Clamp negative pressure to 0 (off by default, so the seed's model is reproduced)."),
    Key("pressure_gradient", "str", "muller2003", choices=("muller2003", "monaghan"),
        follows_solver=True, description="Pressure force form: 'muller2003' is the seed's (p_i+p_j)/(2 rho_i rho_j) grad W "
                    "(Müller 2003 eq. 10), which is grad p/(2 rho) in the bulk, so a resting column "
                    "holds twice rho g H; 'monaghan' is (p_i/rho_i^2 + p_j/rho_j^2) grad W "
                    "(Monaghan 1992), which is grad p/rho."),
    Key("terms", "mapping", COMPUTED,
        description="Which terms of the model are computed."),
    Key("terms.pressure", "bool", True, description="Compute the pressure term."),
    Key("terms.viscosity", "bool", True, description="Compute the viscosity term."),
    Key("terms.gravity", "bool", True, description="Apply gravity."),
    Key("max_particles", "int", 2_000_000, minimum=1,
        description="Largest particle count the scene may make; more is an error."),
    Key("solver", "str", "muller2003", choices=SOLVERS,
        description="The solver that steps the fluid: muller2003 (the seed's compressible model, "
                    "fast); wcsph (weakly compressible SPH, Becker & Teschner 2007: Tait equation of "
                    "state, density error about (v/c0)^2); dfsph (divergence-free SPH, Bender & "
                    "Koschier 2017: iterates to a density tolerance, large time steps); pbf "
                    "(position-based fluids, Macklin & Müller 2013: a few Jacobi iterations of the "
                    "density constraint on positions, the largest steps, for live scenes)."),
    # --- accurate solvers (issue 5) ------------------------------------------------------------------
    Key("kernel", "str", COMPUTED, choices=KERNELS,
        per_solver={"muller2003": "muller2003", "wcsph": "cubic_spline", "dfsph": "cubic_spline",
                    "pbf": "cubic_spline"},
        fixed_for=("muller2003",),
        follows_solver=True, description="Smoothing kernels, support radius effective_radius: muller2003 (poly6 for "
                    "density, spiky for gradients; the seed's), cubic_spline (Monaghan's M4), "
                    "wendland_c2 (Wendland 1995). muller2003's viscosity always uses the viscosity "
                    "kernel's Laplacian."),
    Key("boundary", "str", COMPUTED, choices=BOUNDARY_METHODS,
        per_solver={"muller2003": "collision", "wcsph": "particles", "dfsph": "particles",
                    "pbf": "particles"},
        fixed_for=("muller2003",),
        follows_solver=True, description="Wall model (wcsph, dfsph): collision (the seed's wall rule only: no wall "
                    "contribution to density, so the fluid near walls is under-dense; wcsph only, "
                    "since dfsph's pressure solve must see the walls); particles "
                    "(the fluid's lattice continued into the walls to the kernel support, each wall "
                    "particle of one particle's volume: a resting fluid beside a wall has the bulk's "
                    "density; wcsph pushes back with p_i as Akinci's, dfsph with the mirrored "
                    "pressure and its hydrostatic part, Adami et al. 2012); "
                    "akinci (Akinci et al. 2012: one layer along the wall surface, half a spacing "
                    "behind it, with volumes 1 / sum W, pushing back with p_i; over-dense at the "
                    "wall at rest and less accurate than particles, kept for comparison; figures: "
                    "docs/scene_design.md). Walls "
                    "are free slip; the seed's rule stays as the last guard against penetration."),
    Key("expected_max_speed", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m/s",
        formula=defaults.expected_max_speed,
        description="The largest flow speed the scene expects; sets the default speed_of_sound."),
    Key("speed_of_sound", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, unit="m/s",
        formula=defaults.speed_of_sound,
        description="Numerical sound speed c0 of wcsph: Tait stiffness B = rho_0 c0^2 / 7 and the CFL "
                    "step h / (c0 + v_max); the density varies by about (v_max / c0)^2. Also the "
                    "speed bound of every solver: a particle faster than c0 stops the run "
                    "(SimulationUnstable)."),
    Key("artificial_viscosity", "float", COMPUTED, minimum=0.0, maximum=10.0,
        per_solver={"muller2003": 0.0, "wcsph": 0.1, "dfsph": 0.1, "pbf": 0.0},
        fixed_for=("muller2003", "pbf"),
        follows_solver=True, description="alpha of Monaghan's artificial viscosity (Monaghan 1992; c = speed_of_sound, "
                    "smoothing length effective_radius / 2), wcsph and dfsph; 0 switches the term "
                    "off (not computed)."),
    Key("density_diffusion", "float", 0.0, minimum=0.0, maximum=1.0,
        follows_solver=True, description="delta of the delta-SPH density diffusion (Molteni & Colagrossi 2009), wcsph "
                    "only: the density is then integrated by the continuity equation with this "
                    "diffusive term (typical 0.1); 0: density by summation, term off."),
    Key("adaptive_time_step", "bool", COMPUTED,
        per_solver={"muller2003": False, "wcsph": True, "dfsph": True, "pbf": True},
        follows_solver=True, description="Choose each step's dt as the largest that the CFL condition "
                    "cfl_factor h / (c0 + v_max) (dfsph: velocity only, cfl_factor h / v_max), the "
                    "force condition force_factor sqrt(h / a_max) and the viscous condition 0.125 h^2 / nu "
                    "allow (h = effective_radius; muller2003's c0 = sqrt(gas_constant)), within "
                    "[time_step_min, time_step_max]."),
    Key("cfl_factor", "float", 0.2, minimum=0.0, maximum=1.0, exclusive_minimum=True,
        follows_solver=True, description="lambda of the CFL condition of the adaptive time step (with h the support "
                    "radius; 0.2 h is 0.4 particle spacings, SPlisHSPlasH's default)."),
    Key("force_factor", "float", COMPUTED, minimum=0.0, maximum=1.0, exclusive_minimum=True,
        per_solver={"muller2003": 0.25, "wcsph": 0.25, "dfsph": 0.1, "pbf": 0.1},
        follows_solver=True, description="lambda_F of the force condition dt <= lambda_F sqrt(h / a_max) of the adaptive "
                    "time step (a_max: the largest acceleration, gravity included). Lower it when "
                    "the pressure solve stalls or the flow rattles at large steps; dfsph's and pbf's "
                    "defaults are lower for that reason (figures: docs/scene_design.md, "
                    "force_factor; docs/live_solver_study.md)."),
    Key("neighbour_skin", "float", COMPUTED, minimum=0.0, maximum=1.0,
        per_solver={"muller2003": 0.0, "wcsph": 0.1, "dfsph": 0.0, "pbf": 0.0},
        follows_solver=True, description="Verlet skin of the neighbour lists, as a fraction of the support radius: lists "
                    "reach (1 + skin) h and are rebuilt only when a particle has moved skin h / 2; "
                    "0 searches every step. It trades longer lists for fewer searches, so it pays "
                    "where particles move little per step (wcsph's short acoustic steps), not where "
                    "the fastest particle crosses skin h / 2 within a step or two (dfsph, "
                    "muller2003) (figures: docs/scene_design.md, neighbour_skin)."),
    Key("time_step_min", "float", 1e-6, minimum=0.0, exclusive_minimum=True, unit="s",
        follows_solver=True, description="Smallest adaptive time step."),
    Key("time_step_max", "float", 0.005, minimum=0.0, exclusive_minimum=True, unit="s",
        follows_solver=True, description="Largest adaptive time step."),
    Key("dfsph", "mapping", COMPUTED,
        follows_solver=True, description="Settings of the dfsph solver's two pressure solves (Bender & Koschier 2017)."),
    Key("dfsph.density_tolerance", "float", 0.001, minimum=0.0, exclusive_minimum=True,
        follows_solver=True, description="Constant-density solve: iterate until the average predicted compression "
                    "(rho - rho_0) / rho_0 is at most this (relative)."),
    Key("dfsph.divergence_tolerance", "float", 0.01, minimum=0.0, exclusive_minimum=True,
        follows_solver=True, description="Divergence-free solve: iterate until the average compression rate times dt, "
                    "dt (D rho / D t) / rho_0, is at most this (relative, per step)."),
    Key("dfsph.min_iterations", "int", 2, minimum=1,
        follows_solver=True, description="Fewest iterations of the constant-density solve."),
    Key("dfsph.min_divergence_iterations", "int", 2, minimum=1,
        follows_solver=True, description="Fewest iterations of the divergence-free solve (SPlisHSPlasH 2.19: 1)."),
    Key("dfsph.max_iterations", "int", 100, minimum=1, follows_solver=True, description="Most iterations of each solve."),
    Key("dfsph.divergence_solver", "bool", True,
        follows_solver=True, description="Run the divergence-free solve (off: constant-density solve only)."),
    Key("dfsph.warm_start", "bool", True,
        follows_solver=True, description="Start each solve from half the previous step's pressure (fewer iterations), "
                    "at the particles that move less than 0.05 h in the step."),
    Key("dfsph.relaxation", "float", COMPUTED, minimum=0.0, exclusive_minimum=True, maximum=1.0,
        formula=defaults.relaxation,
        follows_solver=True, description="Relaxation omega of both solves' Jacobi updates. The default is the largest "
                    "that keeps the update as stable on the rest lattice as the plain one (omega = "
                    "1) is for the cubic spline at effective_radius = 2 spacings; a wider support "
                    "with omega = 1 lets the fluid expand. Smaller values take more iterations."),
    Key("pbf", "mapping", COMPUTED,
        follows_solver=True, description="Settings of the pbf solver's density constraint (Macklin & Müller 2013)."),
    Key("pbf.min_iterations", "int", 2, minimum=1,
        follows_solver=True, description="Fewest Jacobi iterations of the density constraint per step."),
    Key("pbf.max_iterations", "int", 4, minimum=1,
        follows_solver=True, description="Most Jacobi iterations per step: the cost of a step is about one "
                    "neighbour search plus two neighbour passes per iteration."),
    Key("pbf.density_tolerance", "float", 0.005, minimum=0.0, exclusive_minimum=True,
        follows_solver=True, description="Stop iterating once the average compression max(rho / rho_0 - 1, 0) is "
                    "at most this (relative)."),
    Key("pbf.relaxation", "float", 0.01, minimum=0.0, exclusive_minimum=True,
        follows_solver=True, description="epsilon of the multipliers' denominator (eq. 11), as a fraction of a bulk "
                    "particle's sum of squared constraint gradients: larger is softer and steadier."),
    Key("pbf.tensile_k", "float", 0.0, minimum=0.0,
        follows_solver=True, description="k of the tensile correction s_corr = -k (W / W(dq))^n (eq. 13), as a "
                    "fraction of the multiplier of a unit compression of a bulk particle; 0: off."),
    Key("pbf.tensile_n", "int", 4, minimum=1,
        follows_solver=True, description="n of the tensile correction (eq. 13)."),
    Key("pbf.tensile_dq", "float", 0.2, minimum=0.0, exclusive_minimum=True, maximum=1.0,
        follows_solver=True, description="dq of the tensile correction (eq. 13), as a fraction of effective_radius."),
    Key("pbf.xsph", "float", 0.02, minimum=0.0, maximum=1.0,
        follows_solver=True, description="c of the XSPH viscosity (eq. 17): each step blends this share of the "
                    "neighbours' kernel-weighted velocity difference into a particle's; 0: off."),
    Key("pbf.vorticity", "float", 0.0, minimum=0.0, unit="m/s",
        follows_solver=True, description="epsilon of the vorticity confinement (eq. 16), which gives back the swirl "
                    "that the position solve and XSPH damp; 0: off (not computed)."),
    Key("pbf.warm_start", "float", 0.5, minimum=0.0, maximum=1.0,
        follows_solver=True, description="Share of the last step's summed multipliers that each step applies before "
                    "its iterations, as dfsph's solves start from the last pressure; 0: each step "
                    "starts from zero, as in the paper."),
    # --- per-solver settings ---------------------------------------------------------------------
    Key("solvers", "mapping", {},
        description="Settings for solvers other than the scene's own: a mapping of solver names, "
                    "each a mapping of per-solver keys (those marked 'Per solver' here, the dfsph "
                    "group included), used only when that solver runs (an override of solver). "
                    "A scene's top-level per-solver keys are its own solver's: a run of another "
                    "solver takes that solver's values from here, else its defaults, and is refused "
                    "naming the keys it needs that have none. A section for the scene's own solver "
                    "wins over the top level."),
    Key("solvers.muller2003", "mapping", {},
        description="The per-solver keys for solver muller2003 (see solvers)."),
    Key("solvers.wcsph", "mapping", {},
        description="The per-solver keys for solver wcsph (see solvers)."),
    Key("solvers.dfsph", "mapping", {},
        description="The per-solver keys for solver dfsph (see solvers)."),
    Key("solvers.pbf", "mapping", {},
        description="The per-solver keys for solver pbf (see solvers)."),
)

SCHEMA = {key.name: key for key in _ALL}

TOP_LEVEL = tuple(name for name in SCHEMA if "." not in name)

# The top-level keys that follow the solver (groups: their children follow too), in table order.
SOLVER_SETTINGS = tuple(name for name in TOP_LEVEL if SCHEMA[name].follows_solver)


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


def markdown_cell(text):
    """Text made safe for one cell of a Markdown table."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown():
    """The scene-key reference (docs/scene_keys.md): one table row per key, in table order."""
    lines = [
        "# Scene keys",
        "",
        "Generated from `sph_ros/scene/schema.py` by `python -m sph_ros.scene --markdown`; do not "
        "edit by hand (a test compares this file with the schema).",
        "",
        "Nested keys are dotted (`container.wall_thickness`); the keys of a fluid region are dotted "
        "under its kind (`fluid.box.min`, given in a scene as `fluid: [{box: {min: ...}}]`).",
        "",
        "| key | value | default | description |",
        "|---|---|---|---|",
    ]
    for name, key in SCHEMA.items():
        shapes = f" Container shapes: {', '.join(key.shapes)}." if key.shapes else ""
        if key.follows_solver:
            shapes += " Per solver (see `solvers`)."
        cells = (key.rule_text(), key.default_words(), key.description + shapes)
        lines.append(f"| `{name}` | " + " | ".join(markdown_cell(cell) for cell in cells) + " |")
    return "\n".join(lines) + "\n"
