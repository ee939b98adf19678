"""The ROS parameters of sim_node: one table for the node's own parameters, the scene schema for the
scene keys, and one validator used at start (declaration) and at run time (set_parameters).

Numbers are declared with dynamic typing so that `publish_rate:=30` (an integer) is accepted for a
float parameter; the type, range and choices are then checked here, and a refusal always names the
parameter, the value and what is allowed. The descriptors still carry the description, the range
(`FloatingPointRange`/`IntegerRange`) and read-only flags, so `ros2 param describe` shows them.

Scene keys are exposed as `scene_overrides.<dotted key>` (not set = the scene file's value), for the
scalar keys of the scene schema; their description and range come from the schema itself.
"""
import math
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

OVERRIDE_PREFIX = "scene_overrides."


@dataclass(frozen=True)
class NodeParameter:
    """One parameter: name, Python type (float/int/bool/str), default, description and limits."""

    name: str
    kind: type
    default: object
    description: str
    minimum: float = None
    maximum: float = None
    choices: tuple = None
    read_only: bool = False
    unit: str = ""
    frame_name: bool = False  # must be a valid frame id (non-empty, no spaces, no leading '/')
    schema_key: object = None  # a scene schema Key: its own check and words are used

    def allowed(self):
        """What is allowed, in words."""
        if self.schema_key is not None:
            return self.schema_key.rule_text() + "; not set: the scene file's value"
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        text = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[self.kind]
        if self.minimum is not None and self.maximum is not None:
            text += f" in [{self.minimum:g}, {self.maximum:g}]"
        elif self.minimum is not None:
            text += f" >= {self.minimum:g}"
        elif self.maximum is not None:
            text += f" <= {self.maximum:g}"
        if self.frame_name:
            text += " (a frame id: non-empty, no spaces, no leading '/')"
        return text + (f" {self.unit}" if self.unit else "")


NODE_PARAMETERS = (
    NodeParameter("scene", str, "tank", "Scene: a preset name (tank, dam_break, glass, ...) or the "
                  "path of a scene YAML file. Read at start.", read_only=True),
    NodeParameter("publish_rate", float, 30.0, "Rate of the particles, particles/sim_time (and "
                  "/clock) messages, wall-clock Hz.", minimum=0.1, maximum=1000.0, unit="Hz"),
    NodeParameter("real_time_factor", float, 1.0, "Target simulated seconds per wall second; 1 keeps "
                  "simulated time in step with the wall clock, 0 runs as fast as possible.",
                  minimum=0.0, maximum=1000.0),
    NodeParameter("frame_id", str, "container", "The container frame: frame_id of clouds and the "
                  "container marker in container output, and the frame gravity/imu inputs may name.",
                  frame_name=True),
    NodeParameter("output_frame", str, "container", "Frame of the published points: 'container' "
                  "(as simulated) or 'world' (rotated by the IMU orientation, frame_id = "
                  "world_frame), so that viewers need no TF.", choices=("container", "world")),
    NodeParameter("world_frame", str, "world", "Name of the fixed world frame (gravity inputs in it "
                  "are rotated into the container; world output is stamped with it).",
                  frame_name=True),
    NodeParameter("reliability", str, "reliable", "QoS reliability of particles and "
                  "particles/sim_time: 'reliable' (RViz's default) or 'best_effort' "
                  "(REP 2003 sensor data). Read at start.", choices=("reliable", "best_effort"),
                  read_only=True),
    NodeParameter("max_acceleration", float, 100.0, "Largest accepted |gravity| or |IMU specific "
                  "force|; longer vectors are rejected.", minimum=0.1, maximum=10000.0, unit="m/s^2"),
    NodeParameter("publish_clock", bool, False, "Publish rosgraph_msgs/Clock on /clock with the "
                  "simulated time and stamp every output with it (for use_sim_time graphs); false "
                  "stamps outputs with the node clock. Read at start.", read_only=True),
    NodeParameter("record", str, "", "Bag directory to record into (rosbag2 layout, MCAP); empty: "
                  "not recording. An existing directory is never overwritten: -2, -3, ... is "
                  "appended. Setting it at run time starts (or, empty, stops) a recording; service "
                  "~/record starts/stops one too."),
    NodeParameter("record_rate", float, 0.0, "Particle frames recorded per second of simulated "
                  "time (the first published cloud at or after each 1/record_rate); 0: the value "
                  "of publish_rate.", minimum=0.0, maximum=1000.0, unit="Hz"),
    NodeParameter("record_flush_s", float, 1.0, "Longest time recorded data waits before it is "
                  "flushed to the disk (fsync), i.e. what a killed process can lose.",
                  minimum=0.05, maximum=60.0, unit="s"),
)


def _type_name(value):
    return {bool: "bool", int: "integer", float: "double", str: "string"}.get(type(value),
                                                                          type(value).__name__)


def check_value(spec, value):
    """The value coerced to the parameter's type, or ValueError naming parameter, value and rule."""
    def refuse(why):
        return ValueError(f"parameter {spec.name}: {value!r} {why}; allowed: {spec.allowed()}")

    if spec.schema_key is not None:
        if spec.kind is list and not isinstance(value, (str, bytes)) and hasattr(value, "__len__"):
            value = list(value)  # rclpy hands arrays over as array.array
        try:
            return spec.schema_key.check(value)
        except ValueError as error:
            raise ValueError(f"parameter {spec.name}: {error}; allowed: {spec.allowed()}") from None

    if spec.kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise refuse(f"is a {_type_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise refuse("is not finite")
    elif spec.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise refuse(f"is a {_type_name(value)}")
    elif spec.kind is bool:
        if not isinstance(value, bool):
            raise refuse(f"is a {_type_name(value)}")
    elif spec.kind is str:
        if not isinstance(value, str):
            raise refuse(f"is a {_type_name(value)}")
    if spec.minimum is not None and value < spec.minimum:
        raise refuse("is below the minimum")
    if spec.maximum is not None and value > spec.maximum:
        raise refuse("is above the maximum")
    if spec.choices is not None and value not in spec.choices:
        raise refuse("is not a choice")
    if spec.frame_name and (not value or value.startswith("/") or any(c.isspace() for c in value)):
        raise refuse("is not a valid frame id")
    return value


def descriptor(spec):
    """The ParameterDescriptor of a NodeParameter (description, range, read-only)."""
    d = ParameterDescriptor()
    d.name = spec.name
    d.description = spec.description + (f" [{spec.unit}]" if spec.unit else "")
    d.read_only = spec.read_only
    d.dynamic_typing = True
    d.type = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
              bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
              list: ParameterType.PARAMETER_DOUBLE_ARRAY}[spec.kind]
    d.additional_constraints = "allowed: " + spec.allowed()
    # A range goes into the descriptor where both ends are finite (rclpy then enforces it too);
    # half-open rules (> 0, >= 8) are stated in additional_constraints and checked here.
    if spec.minimum is not None and spec.maximum is not None:
        if spec.kind in (float, list):
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.minimum),
                                                         to_value=float(spec.maximum), step=0.0)]
        elif spec.kind is int:
            d.integer_range = [IntegerRange(from_value=int(spec.minimum),
                                            to_value=int(spec.maximum), step=1)]
    return d


def cross_check(values):
    """Constraints between node parameters (a dict name -> value); ValueError with the reason."""
    frame_id, world_frame = values.get("frame_id"), values.get("world_frame")
    if frame_id is not None and frame_id == world_frame:
        raise ValueError(f"parameters frame_id and world_frame are both {frame_id!r}; allowed: two "
                         "different frame ids (gravity inputs name one or the other)")


def scene_override_specs():
    """NodeParameters `scene_overrides.<key>` for the scalar keys of the scene schema (description
    and range from the schema), default not set."""
    try:
        from ..scene import schema
    except ImportError:
        return ()
    return tuple(_override_spec(key, entry) for key, entry in _schema_scalars(schema))


# Schema types exposed as parameters, and their ROS types. Lists of regions (`fluid`) and mappings
# are not: a scene file describes those.
_OVERRIDE_TYPES = {"float": float, "int": int, "bool": bool, "str": str, "path": str, "vec3": list}


def _schema_scalars(schema):
    for name, key in schema.SCHEMA.items():
        if key.type in _OVERRIDE_TYPES and not name.startswith("fluid.") and name != "name":
            yield name, key


def _override_spec(name, key):
    text = key.description.rstrip(".") + f". Scene key {name}: {key.rule_text()}, " \
        f"{key.default_words()}; not set: the scene file's value. Read at start."
    return NodeParameter(OVERRIDE_PREFIX + name, _OVERRIDE_TYPES[key.type], None, text,
                         minimum=key.minimum, maximum=key.maximum, read_only=True, schema_key=key)
