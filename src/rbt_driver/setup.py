"""Install script of rbt_driver (ament_python)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "rbt_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rbt developers",
    maintainer_email="rbt@example.org",
    description="Cell controller (interlocks, calibration and test sequence, motor command) and the MCAP recorder.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder = rbt_driver.ros.recorder_node:main",
            "recover = rbt_driver.offline.recover_cli:main",
            "driver = rbt_driver.ros.driver_node:main",
            "session = rbt_driver.ros.session_runner:main",
            "daq = rbt_driver.ros.daq_node:main",

        ],
    },
)
