"""The container's motion from a robot's sensors: body force at the container origin and the frame's
turning (`core.frame.FrameMotion`), from an IMU fixed to the container or from the container's poses
in the world. Pure numpy (no ROS): sim_node and the bench use it alike. docs/robot_loop_inputs.md
states the frames, the filters and their trade-offs.

Frames (REP 103, REP 105): the world frame is fixed, z up, gravity g_w = (0, 0, -g) in it. The
container frame is fixed to the vessel; its orientation R maps container vectors into the world
(v_w = R v_c) and its origin O is at world position p. The simulation runs in the container frame
and takes, between two steps, the body force per mass at O, b_O = R^T (g_w - a_O) (a_O the origin's
acceleration in the world), and the turning w (rad/s) and dw/dt (rad/s^2) in container coordinates.

The IMU (REP 145): `linear_acceleration` is the specific force f_P = a_P - g at its mounting point P,
r_P from O in the container frame, axes aligned with the container's; `angular_velocity` is w in the
container frame. For P fixed in a rigid container,

    a_P = a_O + dw/dt x r_P + w x (w x r_P)

so with b_P = -f_P = g - a_P the body force at the origin is

    b_O = g - a_O = b_P + dw/dt x r_P + w x (w x r_P),

i.e. b_P = b_O + FrameMotion(w, dw).acceleration_at(r_P): the liquid at P at rest in the container
feels b_O plus the frame's own terms there. No IMU measures dw/dt: `ImuMotion` estimates it as
the finite difference of successive angular velocities over their stamps, passed through a
first-order low-pass filter of time constant tau (y += (x - y) dt / (tau + dt); tau = 0: the raw
difference).

Poses: `PoseTracker` fits, over the samples of the last `window` seconds, a quadratic in time to the
origin's world position (a_O = its second derivative) and to the rotation vectors phi_i of
R_latest^T R_i (w = phi'(0), dw/dt = phi''(0), container frame at the latest sample), and evaluates
them at the latest stamp. A constant turning about a fixed axis gives phi(t) = w t exactly, a
constant angular acceleration a quadratic, so both are fitted without error; a smaller window lags
less and amplifies noise more. Until the window holds three samples the motion is taken as
acceleration-free (one sample: at rest, so that a single pose tilts the container).

A sample is never rejected for its stamp (`_Stamps`): a repeated stamp gives nothing to
differentiate (the IMU keeps its last dw/dt, the tracker's newer pose replaces the older), and a
stamp that goes back, or a gap longer than `max_gap` (s), restarts the estimate from that sample,
since a difference across it says nothing about the motion at its end. Every rejection raises `InputRejected` with a
message that names the topic, the value and what is allowed.
"""
import collections
import math
from dataclasses import dataclass, field

import numpy as np

from .core.frame import STILL, FrameMotion

STANDARD_GRAVITY = 9.81
# Above this gap (s) between two samples, an estimate restarts from the later one.
MAX_GAP_S = 0.5
# A rotation matrix whose R^T R is this far from the identity is rejected.
ROTATION_TOLERANCE = 1e-6
# Most pose samples kept (the window is in seconds; this bounds the fit at high input rates).
MAX_POSE_SAMPLES = 256


class InputRejected(ValueError):
    """An input message that is not applied; the message says why."""


@dataclass(frozen=True)
class ContainerMotion:
    """What the simulation takes from a motion input: `body_force` (3,) m/s^2, the body force per
    mass at the container origin in the container frame; `frame_motion` (`FrameMotion`, container
    frame); `orientation` R (3x3, container -> world) where the input gives it, else None;
    `note`: why an estimate restarted with this sample ("" when it did not)."""

    body_force: np.ndarray
    frame_motion: FrameMotion = STILL
    orientation: np.ndarray = None
    note: str = ""


def _show(vector):
    return "(" + ", ".join(f"{c:.6g}" for c in np.ravel(vector)) + ")"


def finite_vector(topic, what, value):
    """`value` as a float (3,) array, or InputRejected naming `topic` and `what`."""
    vector = np.array(value, dtype=np.float64).reshape(-1)
    if vector.shape != (3,):
        raise InputRejected(f"{topic}: {what} {value!r} is not 3 numbers; allowed: [x, y, z]")
    if not np.all(np.isfinite(vector)):
        raise InputRejected(f"{topic}: {what} {_show(vector)} is not finite (NaN or Inf); "
                            "allowed: finite numbers")
    return vector


def check_rotation(topic, rotation):
    """`rotation` as a float (3, 3) proper rotation matrix, or InputRejected."""
    matrix = np.array(rotation, dtype=np.float64)
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise InputRejected(f"{topic}: orientation is not a finite 3x3 rotation; allowed: a unit "
                            "quaternion")
    error = float(np.abs(matrix.T @ matrix - np.eye(3)).max())
    if error > ROTATION_TOLERANCE or np.linalg.det(matrix) < 0.0:
        raise InputRejected(f"{topic}: orientation is not a rotation (|R^T R - I| = {error:.3g}, "
                            f"det {np.linalg.det(matrix):.6g}); allowed: a unit quaternion")
    return matrix


def origin_body_force(body_force_at_point, point, frame_motion):
    """b_O = b_P + dw/dt x r_P + w x (w x r_P) (module docstring): the body force at the container
    origin from the one at `point` r_P (m, container frame) of the turning `frame_motion`."""
    return np.asarray(body_force_at_point, dtype=np.float64) - frame_motion.acceleration_at(point)


def _gap_note(topic, gap, max_gap):
    return (f"{topic}: {gap:.3g} s since the last sample exceeds {max_gap:g} s; the estimate "
            "restarts from this sample")


class _Stamps:
    """The last stamp of one input, and what the next one means for the estimate. A message whose
    stamp does not advance still carries a valid body force, turning rate and orientation, so it is
    never rejected for its stamp: a repeated stamp (a publisher that leaves header.stamp at 0)
    gives nothing to differentiate, and one that goes back (a looped bag, a restarted clock)
    restarts the estimate, as a gap does."""

    def __init__(self, topic, max_gap):
        self.topic = topic
        self.max_gap = float(max_gap)
        self.last_ns = None

    def gap(self, stamp_ns):
        """(seconds since the last stamp or None to restart the estimate, a note to log or "").
        None for the first stamp, one that goes back and one after a gap over `max_gap`; 0.0 for a
        repeated stamp."""
        stamp_ns = int(stamp_ns)
        last, self.last_ns = self.last_ns, stamp_ns
        if last is None:
            return None, ""
        if stamp_ns < last:
            return None, (f"{self.topic}: stamp {stamp_ns * 1e-9:.9f} s is before the last one "
                          f"({last * 1e-9:.9f} s); the estimate restarts from this sample")
        gap = (stamp_ns - last) * 1e-9
        if gap > self.max_gap:
            return None, _gap_note(self.topic, gap, self.max_gap)
        return gap, ""


class ImuMotion:
    """The motion from an IMU fixed to the container at `position` r_P (m, container frame); dw/dt
    from successive angular velocities, low-passed with `time_constant` tau (s; module
    docstring). `update` per message."""

    def __init__(self, position=(0.0, 0.0, 0.0), time_constant=0.05, max_gap=MAX_GAP_S,
                 topic="imu"):
        self.position = finite_vector(topic, "imu_position", position)
        if not float(time_constant) >= 0.0:
            raise ValueError(f"time_constant must be >= 0 s, got {time_constant!r}")
        self.time_constant = float(time_constant)
        self.topic = topic
        self._stamps = _Stamps(topic, max_gap)
        self._last_w = None
        self._dw = np.zeros(3)

    def update(self, stamp_ns, body_force_at_imu, angular_velocity=None):
        """`ContainerMotion` of one IMU message at `stamp_ns` (int ns): `body_force_at_imu` b_P =
        -linear_acceleration (3,), `angular_velocity` w (3,) rad/s or None when the message has
        none (the container is then taken as not turning, and stamps are not needed)."""
        b_p = finite_vector(self.topic, "linear_acceleration", body_force_at_imu)
        if angular_velocity is None:
            self._last_w, self._dw = None, np.zeros(3)
            return ContainerMotion(origin_body_force(b_p, self.position, STILL))
        w = finite_vector(self.topic, "angular_velocity", angular_velocity)
        gap, note = self._stamps.gap(stamp_ns)
        if gap is None or self._last_w is None:
            self._dw = np.zeros(3)
        elif gap > 0.0:  # a repeated stamp keeps the last dw/dt
            raw = (w - self._last_w) / gap
            self._dw = self._dw + (raw - self._dw) * (gap / (self.time_constant + gap))
        self._last_w = w
        frame = FrameMotion(angular_velocity=w, angular_acceleration=self._dw)
        return ContainerMotion(origin_body_force(b_p, self.position, frame), frame, note=note)


def rotation_vector(rotation):
    """The rotation vector phi (3,) of a rotation matrix (|phi| = angle <= pi, rad)."""
    cos = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0],
                     rotation[1, 0] - rotation[0, 1]])
    if angle < 1e-6:
        return axis / 2.0   # sin(angle) ~ angle
    if np.pi - angle < 1e-6:   # half a turn: the axis from the symmetric part
        symmetric = (rotation + np.eye(3)) / 2.0
        column = int(np.argmax(np.diag(symmetric)))
        axis = symmetric[:, column] / np.sqrt(symmetric[column, column])
        return axis * angle
    return axis * (angle / (2.0 * np.sin(angle)))


@dataclass
class _PoseSample:
    stamp_ns: int
    position: np.ndarray
    rotation: np.ndarray


@dataclass
class PoseTracker:
    """The motion of the container from its world poses (module docstring): `update(stamp_ns,
    position, rotation)` per sample; `gravity` g_w (3,) world frame, `window` (s) of the fit."""

    window: float = 0.1
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -STANDARD_GRAVITY]))
    max_gap: float = MAX_GAP_S
    topic: str = "container_pose"

    def __post_init__(self):
        if not float(self.window) > 0.0:
            raise ValueError(f"window must be > 0 s, got {self.window!r}")
        self.window = float(self.window)
        self.gravity = finite_vector(self.topic, "gravity", self.gravity)
        self._stamps = _Stamps(self.topic, self.max_gap)
        self._samples = collections.deque(maxlen=MAX_POSE_SAMPLES)

    def update(self, stamp_ns, position, rotation):
        """`ContainerMotion` after the sample at `stamp_ns` (int ns) of the origin's world
        `position` (3,) m and orientation `rotation` R (3x3, container -> world), or
        InputRejected for a bad value (the tracker then keeps its samples)."""
        p = finite_vector(self.topic, "position", position)
        r = check_rotation(self.topic, rotation)
        gap, note = self._stamps.gap(stamp_ns)
        if gap is None:
            self._samples.clear()
        elif gap == 0.0:  # a repeated stamp: the newer pose replaces the older
            self._samples.pop()
        self._samples.append(_PoseSample(int(stamp_ns), p, r))
        acceleration, w, dw = self._fit()
        return ContainerMotion(r.T @ (self.gravity - acceleration),
                               FrameMotion(angular_velocity=w, angular_acceleration=dw), r, note)

    def _fit(self):
        """(a_O world (3,), w (3,), dw/dt (3,) container frame) at the latest sample."""
        latest = self._samples[-1]
        window_ns = self.window * 1e9
        samples = [s for s in self._samples if latest.stamp_ns - s.stamp_ns <= window_ns]
        if len(samples) < 3:   # too few in the window: the latest three, if there are
            samples = list(self._samples)[-3:]
        zero = np.zeros(3)
        if len(samples) == 1:
            return zero, zero, zero
        t = np.array([(s.stamp_ns - latest.stamp_ns) * 1e-9 for s in samples])
        phi = np.array([rotation_vector(latest.rotation.T @ s.rotation) for s in samples])
        position = np.array([s.position for s in samples])
        if len(samples) == 2:   # a line through two samples: velocity only
            return zero, (phi[0] - phi[1]) / t[0], zero
        design = np.column_stack([np.ones_like(t), t, t * t])
        coefficients = np.linalg.lstsq(design, np.hstack([position, phi]), rcond=None)[0]
        return 2.0 * coefficients[2, :3], coefficients[1, 3:], 2.0 * coefficients[2, 3:]


# ---- prescribed trajectories (tilt --pose, bench sweep's container schedule) ---------------------

# Rest (s) at each end of a pick-and-place move.
PICK_PLACE_REST_S = 0.5


def cycloidal(distance, peak_acceleration, t):
    """Position (m) at `t` s into a rest-to-rest move of `distance` m whose acceleration is
    A sin(2 pi t / T), A = `peak_acceleration` (m/s^2), T = sqrt(2 pi distance / A); 0 before,
    distance after."""
    duration = math.sqrt(2.0 * math.pi * distance / peak_acceleration)
    tau = min(max(t / duration, 0.0), 1.0)
    return distance * (tau - math.sin(2.0 * math.pi * tau) / (2.0 * math.pi))


def rotation_from_rpy(roll, pitch, yaw=0.0):
    """R = Rz(yaw) Ry(pitch) Rx(roll) (3x3, container -> world), angles in radians (REP 103)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@dataclass(frozen=True)
class PoseTrajectory:
    """A container's prescribed world pose: orientation R = Rz(yaw) Ry(pitch) Rx(roll(t)) with
    roll(t) = roll + roll_amplitude sin(2 pi t / period) (degrees), yaw = angular_rate t with
    `spin`; origin on a circle of `circle_radius` (m) in the world xy plane at `angular_rate`
    (rad/s), plus shake_x sin(2 pi frequency t) (m, Hz) along world x and, with `pick_place` (m), a
    move along world x to it and back, each way a `cycloidal` move of `peak_acceleration` (m/s^2)
    followed by PICK_PLACE_REST_S of rest."""

    roll: float = 0.0
    pitch: float = 0.0
    roll_amplitude: float = 0.0
    period: float = 2.0
    shake_x: float = 0.0
    frequency: float = 1.0
    circle_radius: float = 0.0
    angular_rate: float = 0.0
    spin: bool = False
    pick_place: float = None
    peak_acceleration: float = 2.0

    def roll_pitch(self, t):
        """(roll, pitch) in radians at `t` s."""
        roll = self.roll + self.roll_amplitude * math.sin(2.0 * math.pi * t / self.period)
        return math.radians(roll), math.radians(self.pitch)

    def yaw(self, t):
        return self.angular_rate * t if self.spin else 0.0

    def position(self, t):
        """The origin's world position (3,) m at `t` s."""
        angle = self.angular_rate * t
        x = self.circle_radius * math.cos(angle)
        y = self.circle_radius * math.sin(angle)
        x += self.shake_x * math.sin(2.0 * math.pi * self.frequency * t)
        if self.pick_place is not None:
            half = math.sqrt(2.0 * math.pi * self.pick_place / self.peak_acceleration) + PICK_PLACE_REST_S
            phase = t % (2.0 * half)
            x += (cycloidal(self.pick_place, self.peak_acceleration, phase) if phase < half else
                  self.pick_place - cycloidal(self.pick_place, self.peak_acceleration, phase - half))
        return np.array([x, y, 0.0])

    def rotation(self, t):
        """R (3x3, container -> world) at `t` s."""
        return rotation_from_rpy(*self.roll_pitch(t), self.yaw(t))
