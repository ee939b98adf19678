"""The ROS parameters of sim_node: one table for the node's own parameters, the scene schema for the
scene keys, and one validator used at start (declaration) and at run time (set_parameters).

Every parameter is a scene-schema `Key` (type, default, range, choices, unit, description; the
frame-id rule is a Key option), so node parameters and scene keys are checked by the same
`Key.check`. This table is the one source of the node's defaults: config/sim_node.yaml and the
parameter reference docs/parameters.md (`python -m sph_ros.nodes.parameters --markdown`) are
checked against it by test/test_parameters.py.

Numbers are declared with dynamic typing so that `publish_rate:=30` (an integer) is accepted for a
float parameter; the type, range and choices are then checked here, and a refusal always names the
parameter, the value and what is allowed. The descriptors still carry the description, the range
(`FloatingPointRange`/`IntegerRange`) and read-only flags, so `ros2 param describe` shows them.

Scene keys are exposed as `scene_overrides.<dotted key>` (not set = the scene file's value), for the
scalar keys of the scene schema; their description and range come from the schema itself. Set at
run time they rebuild the simulation (sim_node checks the whole scene first and refuses a set that
does not load).
"""
import argparse
import dataclasses

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from ..scene import schema
from ..scene.schema import Invalid, Key, markdown_cell

OVERRIDE_PREFIX = "scene_overrides."
# What leaving a scene override unset means, in the words of its rule.
NOT_SET_TEXT = "not set: the scene file's value"
# What setting a scene override at run time does.
REBUILD_TEXT = ("Set at run time, the simulation is rebuilt with the new overrides and starts "
                "over (also after a blow-up)")

# ROS parameter types of the Key types a parameter may have.
_ROS_TYPES = {"float": ParameterType.PARAMETER_DOUBLE, "int": ParameterType.PARAMETER_INTEGER,
              "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
              "path": ParameterType.PARAMETER_STRING, "vec3": ParameterType.PARAMETER_DOUBLE_ARRAY}
_ROS_TYPE_NAMES = {"float": "double", "int": "integer", "bool": "bool", "str": "string",
                   "path": "string", "vec3": "double[3]"}


@dataclasses.dataclass(frozen=True)
class NodeParameter:
    """One ROS parameter: its `key` (name, type, default, rule, unit, description; checked by
    `key.check`), whether it is read-only (read at start), and whether it may be left unset (a
    scene override: None means the scene file's value)."""

    key: Key
    read_only: bool = False
    optional: bool = False

    @property
    def name(self):
        return self.key.name

    @property
    def default(self):
        return self.key.default

    @property
    def description(self):
        return self.key.description

    def allowed(self):
        """What is allowed, in words."""
        return self.key.rule_text() + (f"; {NOT_SET_TEXT}" if self.optional else "")


def _parameter(name, kind, default, description, read_only=False, **rule):
    return NodeParameter(Key(name, kind, default, description=description, **rule), read_only)


NODE_PARAMETERS = (
    _parameter("scene", "str", "tank", "Scene: a preset name (tank, sealed_tank, glass, bottle, l_tank, "
               "dam_break, ...) or the path of a scene YAML file. Read at start.", read_only=True),
    _parameter("publish_rate", "float", 30.0, "Rate of the particles, particles/sim_time (and "
               "/clock) messages, wall-clock Hz.", minimum=0.1, maximum=1000.0, unit="Hz"),
    _parameter("real_time_factor", "float", 1.0, "Target simulated seconds per wall second; 1 "
               "keeps simulated time in step with the wall clock, 0 runs as fast as possible.",
               minimum=0.0, maximum=1000.0),
    _parameter("frame_id", "str", "container", "The container frame: frame_id of clouds and the "
               "container marker in container output, and the frame gravity/imu inputs may name.",
               frame_name=True),
    _parameter("output_frame", "str", "container", "Frame of the published points: 'container' "
               "(as simulated) or 'world' (rotated by the IMU orientation, frame_id = "
               "world_frame), so that viewers need no TF.", choices=("container", "world")),
    _parameter("world_frame", "str", "world", "Name of the fixed world frame (gravity inputs in it "
               "are rotated into the container; world output is stamped with it).",
               frame_name=True),
    _parameter("publish_tf", "bool", True, "With output_frame 'container', publish the "
               "world_frame -> frame_id transform of the container's pose on /tf once an IMU "
               "orientation or a container_pose has come (where tf2_msgs is installed; the pip route logs the static "
               "transform to publish instead). Turn it off where the robot's own TF tree holds "
               "the container frame."),
    _parameter("publish_surface", "bool", False, "Publish the liquid's surface, reconstructed "
               "from the particles (splashsurf), as a Marker TRIANGLE_LIST on `surface`, in a "
               "thread of its own at surface_rate."),
    _parameter("surface_rate", "float", 2.0, "Most surfaces published per wall second.",
               minimum=0.1, maximum=30.0, unit="Hz"),
    _parameter("povray_dir", "str", "povray", "Directory where ~/save_povray writes POV-Ray "
               "scenes of the current particles (created when missing)."),
    _parameter("reliability", "str", "reliable", "QoS reliability of particles and "
               "particles/sim_time: 'reliable' (RViz's default) or 'best_effort' "
               "(REP 2003 sensor data). Read at start.", read_only=True,
               choices=("reliable", "best_effort")),
    _parameter("max_acceleration", "float", 100.0, "Largest accepted norm of gravity or of the "
               "IMU's specific force; longer vectors are rejected.", minimum=0.1,
               maximum=10000.0, unit="m/s^2"),
    _parameter("imu_position", "vec3", [0.0, 0.0, 0.0], "Where the IMU sits: its point [x, y, z] "
               "in the container frame (axes aligned with the container's). Its reading there is "
               "converted to the body force at the container origin with its angular velocity and "
               "angular acceleration (docs/robot_loop_inputs.md).", unit="m"),
    _parameter("imu_angular_acceleration_time_constant", "float", 0.05, "Time constant of the "
               "first-order low-pass filter on the IMU's angular acceleration, the finite "
               "difference of successive angular velocities over their stamps; 0: the raw "
               "difference.", minimum=0.0, maximum=10.0, unit="s"),
    _parameter("pose_window", "float", 0.1, "Span of the container_pose / container_odom samples "
               "to which a quadratic in time is fitted for the container's acceleration, angular "
               "velocity and angular acceleration; longer is smoother and lags more (about half "
               "the window).", minimum=0.005, maximum=5.0, unit="s"),
    _parameter("publish_clock", "bool", False, "Publish rosgraph_msgs/Clock on /clock with the "
               "simulated time and stamp every output with it (for use_sim_time graphs); false "
               "stamps outputs with the node clock. Read at start.", read_only=True),
    _parameter("guard", "bool", True, "Keep the run alive through a blow-up: a step that leaves a "
               "non-finite value, a particle through a wall or one faster than the scene's "
               "speed_of_sound is rolled back to a recent good state and retried with a smaller "
               "step; repeated failures pause the simulation (status ERROR, the last good cloud "
               "still published, ~/reset starts over). false: the first blow-up stops the "
               "simulation the same way. Read at start.", read_only=True),
    _parameter("record", "str", "", "Bag directory to record into (rosbag2 layout, MCAP); empty: "
               "not recording. An existing directory is never overwritten: -2, -3, ... is "
               "appended. Setting it at run time starts (or, empty, stops) a recording; service "
               "~/record starts/stops one too.", empty_ok=True),
    _parameter("record_rate", "float", 0.0, "Particle frames recorded per second of simulated "
               "time (the first published cloud at or after each 1/record_rate); 0: the value "
               "of publish_rate.", minimum=0.0, maximum=1000.0, unit="Hz"),
    _parameter("record_flush_s", "float", 1.0, "Longest time recorded data waits before it is "
               "flushed to the disk (fsync), i.e. what a killed process can lose.",
               minimum=0.05, maximum=60.0, unit="s"),
)


def check_value(spec, value):
    """The value normalised to the parameter's type (`Key.check`), or ValueError naming the
    parameter, the value, the fault and what is allowed."""
    if spec.key.type == "vec3" and not isinstance(value, (str, bytes)) and hasattr(value, "__len__"):
        value = list(value)  # rclpy hands arrays over as array.array
    try:
        return spec.key.check(value)
    except Invalid as error:
        raise ValueError(f"parameter {spec.name}: {value!r} {error.why} (must be "
                         f"{error.expected}); allowed: {spec.allowed()}") from None


def descriptor(spec):
    """The ParameterDescriptor of a NodeParameter (description, range, read-only)."""
    key = spec.key
    d = ParameterDescriptor()
    d.name = spec.name
    d.description = key.description + (f" [{key.unit}]" if key.unit else "")
    d.read_only = spec.read_only
    d.dynamic_typing = True
    d.type = _ROS_TYPES[key.type]
    d.additional_constraints = "allowed: " + spec.allowed()
    # A range goes into the descriptor where both ends are finite (rclpy then enforces it too);
    # half-open rules (> 0, >= 8) are stated in additional_constraints and checked here.
    if key.minimum is not None and key.maximum is not None:
        if key.type in ("float", "vec3"):
            d.floating_point_range = [FloatingPointRange(from_value=float(key.minimum),
                                                         to_value=float(key.maximum), step=0.0)]
        elif key.type == "int":
            d.integer_range = [IntegerRange(from_value=int(key.minimum),
                                            to_value=int(key.maximum), step=1)]
    return d


def cross_check(values):
    """Constraints between node parameters (a dict name -> value); ValueError with the reason."""
    frame_id, world_frame = values.get("frame_id"), values.get("world_frame")
    if frame_id is not None and frame_id == world_frame:
        raise ValueError(f"parameters frame_id and world_frame are both {frame_id!r}; allowed: two "
                         "different frame ids (gravity inputs name one or the other)")


def scene_override_specs():
    """NodeParameters `scene_overrides.<key>` for the scalar keys of the scene schema (its Key
    under the prefixed name: the same rule and check), not set by default."""
    return tuple(_override_spec(name, key) for name, key in schema.SCHEMA.items()
                 if key.type in _ROS_TYPES and not name.startswith("fluid.") and name != "name")


def _override_spec(name, key):
    text = key.description.rstrip(".") + f". Scene key {name}: {key.rule_text()}, " \
        f"{key.default_words()}; {NOT_SET_TEXT}. {REBUILD_TEXT}."
    return NodeParameter(dataclasses.replace(key, name=OVERRIDE_PREFIX + name, default=None,
                                             description=text), optional=True)


# ---- the parameter reference (docs/parameters.md) -----------------------------------------------------

def _default_text(value):
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if value == "":
        return '`""`'
    return f"`{value}`"


def markdown():
    """The node's parameters as a Markdown document with one table (`--markdown`,
    docs/parameters.md)."""
    rows = ["# sim_node's parameters", "",
            "Generated from `sph_ros/nodes/parameters.py` by `python -m sph_ros.nodes.parameters "
            "--markdown > docs/parameters.md`; config/sim_node.yaml holds the same defaults. Each "
            "parameter has a descriptor (description and range); a bad value is refused with the "
            "reason, at start with exit 2, at run time in the `set_parameters` result.", "",
            "| parameter | type | default | range | description |", "|---|---|---|---|---|"]
    for spec in NODE_PARAMETERS:
        key = spec.key
        rule = key.range_text().removeprefix("in ") or ("a frame id" if key.frame_name else "")
        rule += f" {key.unit}" if key.unit else ""
        description = key.description + (" Read-only." if spec.read_only and "Read at start"
                                          not in key.description else "")
        rows.append(f"| `{spec.name}` | {_ROS_TYPE_NAMES[key.type]} | {_default_text(key.default)} | "
                    f"{markdown_cell(rule.strip())} | {markdown_cell(description)} |")
    rows.append(f"| `{OVERRIDE_PREFIX}<key>` | the key's | not set | the key's | A scalar scene key "
                f"(docs/scene_keys.md) on top of the scene file; {NOT_SET_TEXT}. {REBUILD_TEXT}. |")
    return "\n".join(rows) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m sph_ros.nodes.parameters",
                                     description="Print sim_node's parameters.")
    parser.add_argument("--markdown", action="store_true", required=True,
                        help="as Markdown (docs/parameters.md)")
    parser.parse_args(argv)
    print(markdown(), end="")


if __name__ == "__main__":
    main()
