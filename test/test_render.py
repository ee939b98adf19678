"""`render` draws a bag's frames with matplotlib: a bag written here without ROS (the project's
BagWriter, clouds packed as sim_node packs them, the tank's container marker and scene attached)
holds a block of liquid in the left half of the tank, then the same block in the right half, then
the whole tank; the PNGs, read back with imageio, show the colour map's pixels on the side where
the particles are, the GIF has a frame per picture, and bad input gives one error line and exit
status 2. The container marker's triangles merge back into the scene's closed mesh."""
import subprocess
import sys

import numpy as np
import pytest

from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from geometry_msgs.msg import Point
from sensor_msgs.msg import TimeReference
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker

from sph_ros.io.bag import BagWriter
from sph_ros.io.messages import ns_to_time_msg
from sph_ros.io.pointcloud import pack_particles
from sph_ros.nodes.render import main

SPACING = 0.02
FRAME_PERIOD_NS = 100_000_000           # 0.1 s of simulated time between frames
T0 = 1_790_000_000_000_000_000
FRONT = ["--camera", "10", "-90"]       # looking along +y: x runs left to right in the image


def container_marker(scene, stamp):
    """The container marker as sim_node publishes it: TRIANGLE_LIST, three points per face."""
    marker = Marker(header=Header(stamp=stamp, frame_id="container"), ns="sph_ros/container",
                    id=0, type=Marker.TRIANGLE_LIST, action=Marker.ADD)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = 1.0
    marker.color = ColorRGBA(r=0.6, g=0.8, b=1.0, a=0.25)
    marker.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                     for p in scene.container_vertices[scene.container_faces.reshape(-1)]]
    return marker


def write_bag(path, scene, frames):
    """A bag as sim_node records one: the scene attachment, the container marker, then per frame
    (positions (N, 3), velocities (N, 3)) its sim_time and its cloud with particle ids, frames
    FRAME_PERIOD_NS apart in simulated time."""
    writer = BagWriter(path)
    qos = [QoSProfile(depth=10)]
    writer.add_topic("/particles", "sensor_msgs/msg/PointCloud2", qos)
    writer.add_topic("/particles/sim_time", "sensor_msgs/msg/TimeReference", qos)
    writer.add_topic("/container", "visualization_msgs/msg/Marker", qos)
    writer.attach("sph_ros/scene.yaml", "application/yaml", scene.to_yaml().encode("utf-8"))
    log = T0
    writer.write("/container", serialize_message(container_marker(scene, ns_to_time_msg(0))), log)
    for index, (position, velocity) in enumerate(frames):
        sim_ns = index * FRAME_PERIOD_NS
        header = Header(stamp=ns_to_time_msg(sim_ns), frame_id="container")
        count = len(position)
        cloud = pack_particles(position, velocity, np.full(count, 1000.0), np.zeros(count),
                               header, particle_id=np.arange(count))
        log += 1_000_000
        writer.write("/particles/sim_time", serialize_message(
            TimeReference(header=header, time_ref=ns_to_time_msg(sim_ns))), log)
        log += 1_000_000
        writer.write("/particles", serialize_message(cloud), log)
    writer.close()
    return writer.path


def block_frames(scene):
    """Left block, right block (the lattice of the tank's left or right half, moving), then the
    whole tank at rest."""
    position = np.asarray(scene.positions, dtype=float)
    left = position[position[:, 0] < 0.0]
    right = left.copy()
    right[:, 0] = -right[:, 0]
    moving = np.tile([0.0, 0.0, -0.3], (len(left), 1)) * np.linspace(0, 1, len(left))[:, None]
    return [(left, moving), (right, moving), (position, np.zeros_like(position))]


@pytest.fixture(scope="module")
def tank_bag(tmp_path_factory):
    from sph_ros.scene import build_scene

    scene = build_scene("tank", {"particle_spacing": SPACING})
    return write_bag(tmp_path_factory.mktemp("render") / "blocks", scene, block_frames(scene))


def colour_map_mask(image, cmap="viridis", tolerance=0.16):
    """Pixels (H, W) bool whose colour is near the colour map's (the liquid's, possibly under the
    translucent container) and clearly coloured, not the white or grey of axes and panes."""
    from matplotlib import colormaps

    rgb = image[:, :, :3].astype(float) / 255.0
    lut = colormaps[cmap](np.linspace(0.0, 1.0, 64))[:, :3]
    distance = np.min(np.linalg.norm(rgb[:, :, None, :] - lut[None, None], axis=-1), axis=-1)
    saturation = rgb.max(axis=-1) - rgb.min(axis=-1)
    return (distance < tolerance) & (saturation > 0.25)


def test_marker_triangles_merge_into_the_scenes_closed_mesh():
    import trimesh

    from sph_ros.io.render import marker_mesh
    from sph_ros.scene import build_scene

    scene = build_scene("tank", {"particle_spacing": SPACING})
    vertices, faces = marker_mesh(container_marker(scene, ns_to_time_msg(0)))
    assert len(vertices) == len(scene.container_vertices)
    assert len(faces) == len(scene.container_faces)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight
    expected = trimesh.Trimesh(scene.container_vertices, scene.container_faces, process=False)
    assert mesh.volume == pytest.approx(expected.volume, rel=1e-9)


def test_a_posed_marker_is_moved_by_its_pose():
    """A world-frame marker carries the container's orientation in its pose: a quarter turn about
    z and a shift move every vertex with it."""
    from sph_ros.io.render import marker_mesh
    from sph_ros.scene import build_scene

    scene = build_scene("tank", {"particle_spacing": SPACING})
    marker = container_marker(scene, ns_to_time_msg(0))
    half = np.sqrt(0.5)
    marker.pose.orientation.z, marker.pose.orientation.w = half, half
    marker.pose.position.z = 1.0
    vertices, faces = marker_mesh(marker)
    expected = scene.container_vertices[:, [1, 0, 2]] * [-1.0, 1.0, 1.0] + [0.0, 0.0, 1.0]
    order = lambda v: v[np.lexsort(np.round(v, 9).T)]
    np.testing.assert_allclose(order(vertices), order(expected), atol=1e-9)
    assert len(faces) == len(scene.container_faces)


def test_pictures_show_the_liquid_on_the_side_where_the_particles_are(tank_bag, tmp_path, capsys):
    import imageio.v3 as iio

    out = tmp_path / "pictures"
    assert main([str(tank_bag), "--out", str(out), "--field", "speed", "--size", "400x300",
                 *FRONT, "--gif", "--fps", "5"]) == 0
    printed = capsys.readouterr().out
    assert "3 frames written" in printed and "frames per second" in printed
    images = [iio.imread(out / f"frame_{k:05d}.png") for k in range(3)]
    assert all(image.shape[:2] == (300, 400) for image in images)
    masks = [colour_map_mask(image) for image in images]
    # pixels coloured in one frame and not in the other: the colour bar and the axes cancel
    only_left = masks[0] & ~masks[1]
    only_right = masks[1] & ~masks[0]
    assert only_left.sum() > 2000 and only_right.sum() > 2000
    left_cols = np.nonzero(only_left)[1]
    right_cols = np.nonzero(only_right)[1]
    both = np.concatenate([left_cols, right_cols])
    centre = 0.5 * (both.min() + both.max())
    assert np.mean(left_cols < centre) > 0.95
    assert np.mean(right_cols > centre) > 0.95
    # the whole tank covers both halves
    full_cols = np.nonzero(masks[2] & ~masks[0])[1]
    assert np.mean(full_cols > centre) > 0.9
    # the liquid lies low in the tank: its pixels are in the lower part of the axes
    rows = np.nonzero(only_left)[0]
    assert np.median(rows) > 0.5 * images[0].shape[0]

    gif = iio.imread(out / "animation.gif", index=None)
    assert gif.shape[0] == 3
    assert iio.immeta(out / "animation.gif", index=0)["duration"] == pytest.approx(200, abs=10)
    index = (out / "frames.csv").read_text().splitlines()
    assert index[0] == "frame,sim_time_s,particles" and len(index) == 4
    assert float(index[2].split(",")[1]) == pytest.approx(0.1)


def test_every_and_the_time_span_pick_the_frames(tank_bag, tmp_path, capsys):
    out = tmp_path / "span"
    assert main([str(tank_bag), "--out", str(out), "--start", "0.05", "--every", "2",
                 "--size", "200x150", "--field", "height"]) == 0
    assert sorted(p.name for p in out.glob("frame_*.png")) == ["frame_00000.png"]
    assert "1 frames written" in capsys.readouterr().out


def test_the_renderer_reuses_its_figure_and_colours_by_the_field():
    """Two frames through one FrameRenderer: the same figure, and a frame whose particles all have
    the range's top value is drawn in the colour map's top colour."""
    from matplotlib import colormaps

    from sph_ros.io.render import FrameRenderer

    lower, upper = np.array([-0.2, -0.1, 0.0]), np.array([0.2, 0.1, 0.3])
    renderer = FrameRenderer(lower, upper, field="pressure", value_range=(0.0, 1000.0),
                             size=(320, 240), spacing=SPACING, elevation=10, azimuth=-90)
    figure = renderer.figure
    grid = np.stack(np.meshgrid(np.linspace(-0.15, 0.15, 12), np.linspace(-0.05, 0.05, 5),
                                np.linspace(0.01, 0.09, 5), indexing="ij"), -1).reshape(-1, 3)
    low = renderer.draw(grid, np.zeros(len(grid)), 0.0)
    high = renderer.draw(grid, np.full(len(grid), 1000.0), 0.1)
    assert renderer.figure is figure
    assert low.shape == high.shape == (240, 320, 3)
    def near(image, value):
        colour = np.array(colormaps["viridis"](value)[:3]) * 255
        return int((np.linalg.norm(image.astype(float) - colour, axis=-1) < 20).sum())

    # the colour bar shows both ends in both frames; the particles add many pixels of theirs
    assert near(high, 1.0) > near(low, 1.0) + 500
    assert near(low, 0.0) > near(high, 0.0) + 500
    renderer.close()


@pytest.mark.parametrize("argv, words", [
    (["--field", "temperature"], ["--field", "speed", "pressure", "density", "height"]),
    (["--size", "big"], ["--size", "WIDTHxHEIGHT"]),
    (["--every", "0"], ["--every", ">= 1"]),
    (["--png"], ["--png", "not an option"]),
])
def test_bad_options_give_one_error_line_and_status_2(tank_bag, tmp_path, capsys, argv, words):
    with pytest.raises(SystemExit) as raised:
        main([str(tank_bag), "--out", str(tmp_path / "x"), *argv])
    assert raised.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("render: error:")
    for word in words:
        assert word in err


def test_a_missing_bag_or_an_out_path_that_is_a_file_exits_2_without_a_traceback(tank_bag,
                                                                                tmp_path):
    missing = tmp_path / "no_such_bag"
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.render", str(missing),
                             "--out", str(tmp_path / "out")], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"render: error: BAG {missing}: no such bag (directory or .mcap file)"]
    assert not (tmp_path / "out").exists()
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.render", str(tank_bag),
                             "--out", str(a_file)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(a_file) in lines[0] and "not a folder" in lines[0]
    assert "Traceback" not in result.stderr
