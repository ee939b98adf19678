"""launch/sim.launch.py and config/sph_ros.rviz as a colcon build installs them: the launch file's
plan names executables, parameter files and configs that are installed, the processes it plans
start and talk to each other, the RViz config shows the node's topics in the container frame, and,
where launch_ros imports (apt ROS), the launch description builds."""
import importlib.util
import os
import signal

import pytest
import yaml

import numpy as np
from sensor_msgs.msg import PointCloud2

from conftest import NodeProcess, RosProbe, ros_environment, wait_for
from sph_ros.io import messages as layout
from sph_ros.io.pointcloud import unpack_particles
from sph_ros.nodes.parameters import NODE_PARAMETERS

DOMAIN = 90


def installed_share(workspace):
    return workspace.root / "install" / "sph_ros" / "share" / "sph_ros"


def load_launch_file(workspace):
    path = installed_share(workspace) / "launch" / "sim.launch.py"
    assert path.is_file(), f"{path} is not installed"
    spec = importlib.util.spec_from_file_location("sim_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_name_the_launch_plan_uses_is_installed(colcon_workspace):
    """With every option on, each sph_ros executable the plan starts resolves as `ros2 run` would,
    its parameter file is the installed one and holds every node parameter, and RViz gets the
    installed config; rviz2 is the only executable from another package."""
    launch = load_launch_file(colcon_workspace)
    share = str(installed_share(colcon_workspace))
    plan = launch.launch_plan({"rviz": "true", "view": "true", "tilt": "--roll 20"}, share)
    assert [p["executable"] for p in plan] == ["sim_node", "rviz2", "view", "tilt"]
    for process in plan:
        if process["package"] == "sph_ros":
            colcon_workspace.executable("sph_ros", process["executable"])
        else:
            assert process["package"] == "rviz2"
    params_file = plan[0]["parameters"][0]
    assert os.path.isfile(params_file)
    values = yaml.safe_load(open(params_file))["/**"]["ros__parameters"]
    assert set(values) == {spec.name for spec in NODE_PARAMETERS}
    rviz_config = plan[1]["arguments"][plan[1]["arguments"].index("-d") + 1]
    assert os.path.isfile(rviz_config)
    assert plan[3]["arguments"] == ["--roll", "20"]
    # the defaults start the node alone; a scene argument goes on top of the parameter file
    default = launch.launch_plan({}, share)
    assert [p["executable"] for p in default] == ["sim_node"]
    scene = launch.launch_plan({"scene": "glass"}, share)
    assert scene[0]["parameters"][1] == {"scene": "glass"}
    with pytest.raises(ValueError, match="allowed: true or false"):
        launch.launch_plan({"rviz": "yes"}, share)


def test_the_rviz_config_shows_the_node_in_the_container_frame(colcon_workspace):
    """The installed RViz config: Fixed Frame `container`, the particle cloud on /particles coloured
    by one of its fields, and the container marker on /container with Transient Local durability
    (the node publishes it once, latched)."""
    config = yaml.safe_load(open(installed_share(colcon_workspace) / "config" / "sph_ros.rviz"))
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "container"
    displays = {d["Class"]: d for d in manager["Displays"]}
    cloud = displays["rviz_default_plugins/PointCloud2"]
    assert cloud["Topic"]["Value"] == "/" + layout.PARTICLES_TOPIC
    assert cloud["Color Transformer"] == "Intensity"
    assert cloud["Channel Name"] in layout.PARTICLE_FIELDS
    marker = displays["rviz_default_plugins/Marker"]
    assert marker["Topic"]["Value"] == "/" + layout.CONTAINER_TOPIC
    assert marker["Topic"]["Durability Policy"] == "Transient Local"
    assert marker["Topic"]["Reliability Policy"] == "Reliable"


def test_the_planned_node_and_tilt_run_together(colcon_workspace, tmp_path):
    """The plan's sim_node and tilt, started with the arguments and parameter file a launch would
    give them: the node comes up on the installed parameter file with the launch's scene, and the
    tilt's 20-degree roll reaches it: the liquid moves to the low (-y) side."""
    launch = load_launch_file(colcon_workspace)
    share = str(installed_share(colcon_workspace))
    plan = launch.launch_plan({"scene": "tank", "tilt": "--roll 20 --no-keys --rate 10"}, share)
    env = ros_environment(DOMAIN, colcon_workspace.env, NUMBA_NUM_THREADS=1)
    node_args = ["--ros-args", "--params-file", plan[0]["parameters"][0],
                 "-p", f"scene:={plan[0]['parameters'][1]['scene']}",
                 "-p", "scene_overrides.particle_spacing:=0.02"]
    probe = RosProbe(DOMAIN, "launch_probe")
    clouds = probe.subscribe(PointCloud2, layout.PARTICLES_TOPIC, keep=5)
    processes = [NodeProcess([colcon_workspace.executable("sph_ros", "sim_node"), *node_args],
                             env, tmp_path, "sim_node"),
                 NodeProcess([colcon_workspace.executable("sph_ros", "tilt"), *plan[1]["arguments"]],
                             env, tmp_path, "tilt")]
    try:
        def mean_y():
            cloud = clouds.last()
            return float(np.mean(unpack_particles(cloud)["y"])) if cloud else 0.0
        wait_for(lambda: mean_y() < -0.01, what="the liquid on the low side of the rolled tank")
        assert all(p.alive() for p in processes), [p.output() for p in processes]
        assert clouds.last().header.frame_id == "container"
    finally:
        for process in processes:
            process.signal(signal.SIGINT)
        for process in processes:
            try:
                process.wait(20)
            finally:
                process.kill()
        probe.close()


def test_the_launch_description_builds_where_launch_ros_imports(colcon_workspace):
    """Where launch and launch_ros are installed (apt ROS), generate_launch_description() declares
    every argument of the plan."""
    if importlib.util.find_spec("launch_ros") is None or importlib.util.find_spec("launch") is None:
        pytest.skip("launch_ros is not installed (not on PyPI): the plan tests above stand in")
    launch = load_launch_file(colcon_workspace)
    description = launch.generate_launch_description()
    from launch.actions import DeclareLaunchArgument
    declared = {a.name for a in description.entities if isinstance(a, DeclareLaunchArgument)}
    assert declared == set(launch.ARGUMENTS)
