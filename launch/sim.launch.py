"""Launch sim_node with its parameter file, and optionally RViz, the web viewer and a tilt.

    ros2 launch sph_ros sim.launch.py                        # the node on config/sim_node.yaml
    ros2 launch sph_ros sim.launch.py rviz:=true             # with RViz on config/sph_ros.rviz
    ros2 launch sph_ros sim.launch.py view:=true             # with the web viewer (view)
    ros2 launch sph_ros sim.launch.py scene:=glass tilt:="--roll-amplitude 10 --period 2"

Arguments: `params_file` (default: the installed config/sim_node.yaml), `scene` (a preset name or
scene path; empty keeps the params file's), `rviz` and `view` (true/false), `view_port` (the web
page's port), `tilt` (tilt's command-line arguments; empty starts no tilt).

`launch_plan()` says what to start from the arguments as plain data, so that the names this file
uses are checked where launch_ros is not installed (the pip route); `generate_launch_description()`
turns the plan into launch_ros actions.
"""
import os
import shlex

PACKAGE = "sph_ros"
PARAMS_FILE = os.path.join("config", "sim_node.yaml")
RVIZ_CONFIG = os.path.join("config", "sph_ros.rviz")
ARGUMENTS = {
    "params_file": ("", "sim_node's parameter file; empty: the installed config/sim_node.yaml"),
    "scene": ("", "scene preset name or scene YAML path; empty: the parameter file's"),
    "rviz": ("false", "start RViz on config/sph_ros.rviz"),
    "view": ("false", "start the web viewer (view) on http://127.0.0.1:<view_port>"),
    "view_port": ("8080", "port of the web viewer's page"),
    "tilt": ("", "tilt's arguments, e.g. \"--roll 20\"; empty: no tilt"),
}


def _true(text):
    value = text.strip().lower()
    if value not in ("true", "false"):
        raise ValueError(f"launch argument is {text!r}; allowed: true or false")
    return value == "true"


def launch_plan(arguments, share):
    """The processes to start as dicts (package, executable, arguments, parameters), from the
    launch `arguments` (name -> text; missing ones take ARGUMENTS' defaults) and the package's
    installed share directory `share`."""
    values = {name: arguments.get(name, default) for name, (default, _) in ARGUMENTS.items()}
    parameters = [values["params_file"] or os.path.join(share, PARAMS_FILE)]
    if values["scene"]:
        parameters.append({"scene": values["scene"]})
    plan = [{"package": PACKAGE, "executable": "sim_node", "arguments": [],
             "parameters": parameters}]
    if _true(values["rviz"]):
        plan.append({"package": "rviz2", "executable": "rviz2",
                     "arguments": ["-d", os.path.join(share, RVIZ_CONFIG)], "parameters": []})
    if _true(values["view"]):
        plan.append({"package": PACKAGE, "executable": "view",
                     "arguments": ["--port", values["view_port"]], "parameters": []})
    if values["tilt"].strip():
        plan.append({"package": PACKAGE, "executable": "tilt",
                     "arguments": shlex.split(values["tilt"]), "parameters": []})
    return plan


def generate_launch_description():
    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    def start(context):
        values = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
        share = get_package_share_directory(PACKAGE)
        return [Node(package=p["package"], executable=p["executable"], arguments=p["arguments"],
                     parameters=p["parameters"], output="screen")
                for p in launch_plan(values, share)]

    declared = [DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in ARGUMENTS.items()]
    return LaunchDescription(declared + [OpaqueFunction(function=start)])
