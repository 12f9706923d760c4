"""ament_python package dp_walker: also installable with plain pip."""
from glob import glob
import os

from setuptools import find_packages, setup

package_name = "dp_walker"


def data_tree(src, dst):
    """(install dir, [files]) pairs for every folder under ``src``."""
    out = []
    for root, _dirs, files in os.walk(src):
        paths = [os.path.join(root, f) for f in files if not f.endswith(".tmp")]
        if paths:
            out.append((os.path.join(dst, os.path.relpath(root, src)), paths))
    return out


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *data_tree("policies", os.path.join("share", package_name, "policies")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dp_walker maintainers",
    maintainer_email="maintainers@dp-walker.invalid",
    description="Walking velocity control by dynamic programming on ROS 2 Jazzy",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "walker_dp = walker_dp_controller.cli:main",
            "walker_sim = walker_sim.sim_node:main",
            "walker_dp_controller = walker_dp_controller.node:main",
            "walker_record = walker_sim.record_node:main",
            "walker_replay = walker_sim.replay:main",
            "walker_demo = walker_dp_controller.demo:main",
        ],
    },
)
