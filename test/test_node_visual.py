"""sim_node's outputs for viewers: `~/save_povray` writes a POV-Ray scene of the current particles,
`publish_surface` publishes the liquid's surface on `surface`, and the world-to-container transform
(/tf where tf2_msgs imports; on the pip route the log names the static transform to publish)."""
import importlib.util
import math

import numpy as np
import pytest

from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from conftest import FAST_SCENE, RosProbe, start_sim_node, wait_for
from sph_ros.io import messages as layout
from sph_ros.nodes.visual_outputs import container_transform, surface_marker

DOMAIN = 91
SPACING = 0.02  # FAST_SCENE's
STILL_DEPTH = 0.1  # the tank's fill, m


def test_the_container_transform_is_the_imu_orientation():
    """A 30-degree roll of the container gives the world -> container transform of that roll, at
    the world's origin, between the named frames."""
    roll = math.radians(30.0)
    rotation = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)],
                         [0, math.sin(roll), math.cos(roll)]])
    transform = container_transform(rotation, None, "world", "container")
    assert (transform.header.frame_id, transform.child_frame_id) == ("world", "container")
    q = transform.transform.rotation
    np.testing.assert_allclose([q.x, q.y, q.z, q.w], [math.sin(roll / 2), 0, 0, math.cos(roll / 2)],
                               atol=1e-12)
    t = transform.transform.translation
    assert (t.x, t.y, t.z) == (0.0, 0.0, 0.0)
    moved = container_transform(rotation, None, "world", "container", (0.5, -0.25, 1.0))
    t = moved.transform.translation
    assert (t.x, t.y, t.z) == (0.5, -0.25, 1.0)


def test_the_surface_marker_lists_each_triangle_s_corners():
    """A two-triangle mesh becomes six TRIANGLE_LIST points, corner by corner."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    triangles = np.array([[0, 1, 2], [2, 1, 3]])
    marker = surface_marker(vertices, triangles, None)
    assert marker.type == Marker.TRIANGLE_LIST
    assert [(p.x, p.y) for p in marker.points] == [(0, 0), (1, 0), (0, 1), (0, 1), (1, 0), (1, 1)]


@pytest.fixture(scope="module")
def node(colcon_workspace, tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("node_visual")
    process = start_sim_node(colcon_workspace, log_dir, DOMAIN, *FAST_SCENE,
                             "-p", "publish_surface:=true", "-p", "surface_rate:=5.0",
                             "-p", f"povray_dir:={log_dir / 'povray'}")
    probe = RosProbe(DOMAIN, "visual_probe")
    try:
        yield process, probe
    finally:
        probe.close()
        process.kill()


def test_save_povray_writes_the_current_particles(node):
    """~/save_povray answers with the path of a POV-Ray 3.7 scene holding one blob sphere per
    particle and the container as a mesh2."""
    process, probe = node
    name = "/sim_node/" + layout.SAVE_POVRAY_SERVICE.removeprefix("~/")
    wait_for(lambda: "solver ready" in process.output(), what="the node's start")
    response = None

    def saved():
        nonlocal response
        response = probe.call(Trigger, name, Trigger.Request())
        return response.success
    wait_for(saved, what="a successful ~/save_povray (after the first cloud)")
    text = open(response.message).read()
    assert text.startswith("#version 3.7;") or "#version 3.7;" in text.splitlines()[:5]
    assert "mesh2" in text and "blob" in text
    particles = 20 * 10 * 5  # the tank's 0.4 x 0.2 x 0.1 m of water at 2 cm
    assert text.count("sphere") >= particles


def test_publish_surface_gives_the_liquid_s_surface(node):
    """With publish_surface the node publishes TRIANGLE_LIST surfaces in the container frame whose
    top lies within one spacing of the still depth and whose extent is the tank's floor."""
    process, probe = node
    surfaces = probe.subscribe(Marker, layout.SURFACE_TOPIC, keep=3)
    surfaces.wait_count(2, what="surface markers")
    marker = surfaces.last()
    assert marker.type == Marker.TRIANGLE_LIST and marker.header.frame_id == "container"
    points = np.array([[p.x, p.y, p.z] for p in marker.points])
    assert len(points) % 3 == 0 and len(points) >= 300
    assert abs(points[:, 2].max() - STILL_DEPTH) < SPACING
    assert points[:, 0].max() - points[:, 0].min() > 0.35  # the 0.4 m long floor
    if importlib.util.find_spec("tf2_msgs") is None:  # the pip route: the log says what to do
        assert "static_transform_publisher --frame-id world --child-frame-id container" \
            in process.output()
