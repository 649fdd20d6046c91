"""ament_python package boiler_ctrl: installable with pip (tools/setup.sh) or colcon."""

from glob import glob

from setuptools import find_packages, setup

package_name = "boiler_ctrl"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.json") + glob("config/*.xml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="boiler_ctrl maintainers",
    maintainer_email="controls@boiler-ctrl.example.com",
    description="Supervisory combustion controller for coal-fired boilers (ROS 2 Jazzy).",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "boiler-ctrl = boiler_ctrl.commands.cli:main",
            "sensor_replay = boiler_ctrl.nodes.sensor_replay:main",
            "predictor = boiler_ctrl.nodes.predictor:main",
            "optimizer = boiler_ctrl.nodes.optimizer:main",
            "setpoint = boiler_ctrl.nodes.setpoint:main",
            "recorder = boiler_ctrl.nodes.recorder:main",
            "plant_sim = boiler_ctrl.nodes.plant_sim:main",
            "dcs_bridge = boiler_ctrl.nodes.dcs_bridge:main",
        ],
    },
)
