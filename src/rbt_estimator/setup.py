"""Install script of rbt_estimator (ament_python)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "rbt_estimator"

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
    description=(
        "Roller acceleration, inertia (Jc) identification, slip and inertia-corrected brake force and friction; "
        "live node and offline tools."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "replay = rbt_estimator.ros.replay_node:main",
            "estimate = rbt_estimator.offline.estimate_cli:main",
            "estimator = rbt_estimator.ros.estimator_node:main",
            "fit = rbt_estimator.offline.fit_cli:main",

        ],
    },
)
