"""Install sph_ros as an ament_python package (colcon) or a plain editable package (pip)."""
import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "sph_ros"


def data_tree(folder):
    """(share/sph_ros/<dir>, [files]) pairs for every file under `folder`."""
    pairs = {}
    for path in glob(os.path.join(folder, "**", "*"), recursive=True):
        if os.path.isfile(path):
            target = os.path.join("share", PACKAGE, os.path.dirname(path))
            pairs.setdefault(target, []).append(path)
    return sorted(pairs.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ]
    + data_tree("config")
    + data_tree("launch"),
    package_data={PACKAGE: []},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="sph_ros maintainers",
    maintainer_email="maintainers@sph-ros.org",
    description="Live SPH fluid simulation for ROS 2",
    license="Apache-2.0",
    license_files=["LICENSE"],
    entry_points={
        "console_scripts": [
            "sim_headless = sph_ros.nodes.headless:main",
            "bench = sph_ros.bench.cli:main",
            "sim_node = sph_ros.nodes.sim_node:main",
            "tilt = sph_ros.nodes.tilt:main",
            "replay = sph_ros.nodes.replay:main",
            "view = sph_ros.nodes.view:main",
            "render = sph_ros.nodes.render:main",
        ],
    },
)
