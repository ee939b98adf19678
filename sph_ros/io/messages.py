"""The layouts of the messages sim_node publishes: the one place for topic names, the particle point
layout and the simulated-time convention. Readers (tests, recorder, replay, analysis) import these.

Particles (`sensor_msgs/msg/PointCloud2` on `particles`): one point per particle, `height = 1`,
little-endian FLOAT32 fields `x y z vx vy vz density pressure` at offsets 0, 4, ... 28, then the
UINT32 field `id` at offset 32 (point_step 36, row_step = 36 x width). Units: m, m/s, kg/m^3, Pa.
`id` is the particle's index in the scene's initial particles: particles leave a run (spilled over
an open container's rim), so a row index does not name the same particle from one cloud to the
next, and the id does. Points are in id order. `header.frame_id` is the frame of the points.
Clouds recorded before the id field have the eight FLOAT32 fields alone (point_step 32:
`LEGACY_PARTICLE_DTYPE`); readers here accept both.

Simulated time of a particles message (exact, whether or not `/clock` is published):
every particles message is preceded by one `sensor_msgs/msg/TimeReference` on `particles/sim_time`
whose `header.stamp` equals the cloud's `header.stamp` to the nanosecond and whose `time_ref` is the
simulated time of the state in the cloud. With `publish_clock: true` the cloud's stamp *is* the
simulated time as well (so `time_ref == header.stamp`). Simulated time is carried in integer
nanoseconds (`builtin_interfaces/Time`): `sim_time_ns = round(sim.time * 1e9)`; `source` names the
node's time source, `"sph_ros/sim_time"`. A standard message type was chosen over a custom one so
that recorders, `ros2 bag` and Foxglove decode it without extra packages.

The liquid's outputs, published with each cloud (just after it, with the cloud's stamp; the
simulated time of each is that of the cloud, read from `particles/sim_time` by stamp):
- `container/wrench` (`geometry_msgs/msg/WrenchStamped`): the mean force (N) and torque (N m, about
  the container origin) the liquid exerted on the container over the simulated interval since the
  previous cloud (none with the first cloud of a run, a reset or a rebuild; while paused or halted
  no time passes and the last one comes again); `header.frame_id` is the cloud's frame (container,
  or world with the vectors rotated as the points are).
- `liquid/center_of_mass` (`geometry_msgs/msg/PointStamped`): the liquid's centre of mass (m), in
  the cloud's frame; NaN when no liquid is left.
- `liquid/probes` (`diagnostic_msgs/msg/DiagnosticArray`, only for a scene with `probes`):
  `header` = the cloud's stamp with `frame_id` the container frame, one `DiagnosticStatus` per
  probe in the scene's order: `name` the probe's name, `hardware_id` its kind (`pressure` or
  `elevation`), `level` OK, `message` the value with its unit, and `values` the keys `value`,
  `unit`, `x`, `y`, `z` (`PROBE_KEYS`; numbers as Python `repr` strings, the point in the
  container frame). A pressure probe's value is Pa, an elevation probe's the free surface's height
  z in m, container frame. A standard type, since custom messages cannot be built on the pip route.
"""
import numpy as np

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import PointField

# Topics and services of sim_node (relative names; `~/` ones are private to the node).
PARTICLES_TOPIC = "particles"
SIM_TIME_TOPIC = "particles/sim_time"
CONTAINER_TOPIC = "container"
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"
GRAVITY_TOPIC = "gravity"
IMU_TOPIC = "imu"
# The container's pose in the world (geometry_msgs/PoseStamped; nav_msgs/Odometry on the other).
CONTAINER_POSE_TOPIC = "container_pose"
CONTAINER_ODOM_TOPIC = "container_odom"
RESET_SERVICE = "~/reset"
PAUSE_SERVICE = "~/pause"
SAVE_POVRAY_SERVICE = "~/save_povray"
SURFACE_TOPIC = "surface"
TF_TOPIC = "/tf"
WRENCH_TOPIC = "container/wrench"
CENTER_OF_MASS_TOPIC = "liquid/center_of_mass"
PROBES_TOPIC = "liquid/probes"

SIM_TIME_SOURCE = "sph_ros/sim_time"

# The float fields of a particle (the `fields` of `ParticleFrames.data`), then the id field.
PARTICLE_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "density", "pressure")
PARTICLE_ID_FIELD = "id"
CLOUD_FIELDS = PARTICLE_FIELDS + (PARTICLE_ID_FIELD,)
PARTICLE_DTYPE = np.dtype({
    "names": list(CLOUD_FIELDS),
    "formats": ["<f4"] * len(PARTICLE_FIELDS) + ["<u4"],
    "offsets": [4 * i for i in range(len(CLOUD_FIELDS))],
    "itemsize": 4 * len(CLOUD_FIELDS),
})
POINT_STEP = PARTICLE_DTYPE.itemsize  # 36 bytes
# The layout before the id field: the same float fields at the same offsets.
LEGACY_PARTICLE_DTYPE = np.dtype({
    "names": list(PARTICLE_FIELDS),
    "formats": ["<f4"] * len(PARTICLE_FIELDS),
    "offsets": [4 * i for i in range(len(PARTICLE_FIELDS))],
    "itemsize": 4 * len(PARTICLE_FIELDS),
})
LEGACY_POINT_STEP = LEGACY_PARTICLE_DTYPE.itemsize  # 32 bytes
# Ids stay below the uint32 patterns that read as float32 inf/NaN (exponent bits all set), so a
# finiteness check may run over every 4-byte word of a point, contiguous, id included.
MAX_PARTICLE_ID = 0x7F800000 - 1


def particle_point_fields():
    """The PointField list of the particle layout (fresh objects: messages own their fields)."""
    return [PointField(name=name, offset=PARTICLE_DTYPE.fields[name][1],
                       datatype=PointField.UINT32 if name == PARTICLE_ID_FIELD else PointField.FLOAT32,
                       count=1) for name in CLOUD_FIELDS]


def legacy_point_fields():
    """The PointField list of the layout before the id field (eight FLOAT32 fields)."""
    return [PointField(name=name, offset=LEGACY_PARTICLE_DTYPE.fields[name][1],
                       datatype=PointField.FLOAT32, count=1) for name in PARTICLE_FIELDS]


# The keys of a probe's DiagnosticStatus on liquid/probes, in order.
PROBE_KEYS = ("value", "unit", "x", "y", "z")


def probe_array(header, probes, values):
    """The `liquid/probes` DiagnosticArray: `probes` the specs (name, kind, point, unit) in order,
    `values` {name: value}."""
    status = []
    for probe in probes:
        value = float(values[probe.name])
        x, y, z = (float(c) for c in probe.point)
        fields = (repr(value), probe.unit, repr(x), repr(y), repr(z))
        status.append(DiagnosticStatus(
            level=DiagnosticStatus.OK, name=probe.name, hardware_id=probe.kind,
            message=f"{value:.6g} {probe.unit}",
            values=[KeyValue(key=k, value=v) for k, v in zip(PROBE_KEYS, fields)]))
    return DiagnosticArray(header=header, status=status)


def probe_readings(array):
    """{name: (kind, value, unit, point (3,))} of a `liquid/probes` DiagnosticArray."""
    out = {}
    for status in array.status:
        fields = {kv.key: kv.value for kv in status.values}
        point = np.array([float(fields[k]) for k in ("x", "y", "z")])
        out[status.name] = (status.hardware_id, float(fields["value"]), fields["unit"], point)
    return out


def seconds_to_ns(seconds):
    """Simulated seconds (float) to the integer nanoseconds every message carries."""
    return int(round(float(seconds) * 1e9))


def ns_to_time_msg(ns):
    """Integer nanoseconds (>= 0) to `builtin_interfaces/Time`."""
    ns = int(ns)
    if ns < 0:
        raise ValueError(f"time must be >= 0 ns, got {ns}")
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def time_msg_to_ns(stamp):
    """`builtin_interfaces/Time` to integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def quaternion_to_matrix(x, y, z, w):
    """The rotation matrix of the unit quaternion (x, y, z, w) (ROS order)."""
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ])
