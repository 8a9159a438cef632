"""Install script of rbt_common (ament_python)."""


from glob import glob

from setuptools import find_packages, setup

package_name = "rbt_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config/cells", glob("config/cells/*.yaml")),

    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rbt developers",
    maintainer_email="rbt@example.org",
    description=("ROS-free shared pieces of rbt: tire models and .tir files, the cell-configuration schema, "
                 "configuration fields, sample-block types and time stamps."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [

        ],
    },
)
