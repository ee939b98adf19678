"""A bag is self-contained: a run on a mesh container (the L-shaped tank), recorded the way sim_node
records it (`Recorder`, `describe_run`, applied inputs, frames with their simulated times), still
re-simulates exactly after the scene file and the mesh are gone. In-process, no ROS graph.
"""
import shutil

import numpy as np

from rclpy.qos import QoSProfile
from geometry_msgs.msg import Vector3, Vector3Stamped
from sensor_msgs.msg import TimeReference
from std_msgs.msg import Header

from sph_ros.io.bag import BagReader
from sph_ros.io.messages import SIM_TIME_SOURCE, ns_to_time_msg, seconds_to_ns
from sph_ros.io.pointcloud import pack_particles
from sph_ros.io.recorder import Recorder, describe_run
from sph_ros.nodes.resimulate import Resimulation
from sph_ros.nodes.runner import warm_up
from sph_ros.scene.loader import config_dir
from sph_ros.simulation import Simulation

APPLIED = ("/sim_node/applied/gravity", "/sim_node/applied/reset")


def test_a_mesh_scene_bag_resimulates_after_its_files_are_gone(tmp_path):
    """A bag of a mesh scene re-simulates from its attachments after the scene's files are gone."""
    scene_dir = tmp_path / "scene" / "scenes"
    (tmp_path / "scene" / "meshes").mkdir(parents=True)
    scene_dir.mkdir()
    shutil.copy(config_dir() / "scenes" / "l_tank.yaml", scene_dir / "l_tank.yaml")
    shutil.copy(config_dir() / "meshes" / "l_tank.stl", tmp_path / "scene" / "meshes")
    sim = Simulation.from_scene(str(scene_dir / "l_tank.yaml"), {"time_step": 0.001})
    warm_up(sim)
    recorder = Recorder(tmp_path / "bag", record_rate=200.0)
    bag = recorder.start()
    qos = [QoSProfile(depth=10)]
    recorder.topic("/particles", "sensor_msgs/msg/PointCloud2", qos)
    recorder.topic("/particles/sim_time", "sensor_msgs/msg/TimeReference", qos)
    for topic in APPLIED:
        recorder.topic(topic, "geometry_msgs/msg/Vector3Stamped", qos)
    describe_run(recorder, sim.scene, {"frame_id": "container", "output_frame": "container"},
                 "/sim_node", APPLIED)
    frames = 0
    for k in range(60):
        if k == 20:                       # a tilt, applied between two steps as the runner does
            sim.gravity = (0.0, 3.36, -9.22)
            recorder.message(APPLIED[0], Vector3Stamped(
                header=Header(stamp=ns_to_time_msg(seconds_to_ns(sim.time)), frame_id="container"),
                vector=Vector3(x=0.0, y=3.36, z=-9.22)))
        sim.step()
        state, time_ns = sim.state, seconds_to_ns(sim.time)
        header = Header(stamp=ns_to_time_msg(10**18 + k), frame_id="container")
        frames += recorder.frame(time_ns, [
            ("/particles/sim_time", TimeReference(header=header, time_ref=ns_to_time_msg(time_ns),
                                                  source=SIM_TIME_SOURCE)),
            ("/particles", pack_particles(state.position, state.velocity, state.density,
                                          state.pressure, header))])
    assert recorder.stop() and recorder.status()["error"] is None
    assert frames == 13                   # t = 1 ms, then one per 5 ms period up to 60 ms
    shutil.rmtree(tmp_path / "scene")     # the scene file and its mesh are gone

    with BagReader(bag) as reader:
        names = {a.name for a in reader.attachments()}
        assert "sph_ros/scene.yaml" in names and "sph_ros/files/0/l_tank.stl" in names
        job = Resimulation(reader, folder=str(tmp_path / "extracted"))
        results = list(job.run())
    assert job.sim.scene.name == "l_tank" and job.sim.particle_count == sim.particle_count
    assert len(results) == frames and job.stopped is None
    assert all(r["max"] == 0.0 and r["time_ns"] == r["sim_time_ns"] for r in results)
    assert np.isclose(results[-1]["time_ns"] / 1e9, 0.060, atol=1e-9)
