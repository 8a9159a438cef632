"""Install script of rbt_tools (ament_python)."""

from setuptools import find_packages, setup

package_name = "rbt_tools"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/foxglove_test_layout.json"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rbt developers",
    maintainer_email="rbt@example.org",
    description=("Diagnostic executables for a graph without the ros2 CLI (message probes, throughput), "
                 "the Foxglove bridge, the per-sample bag tool and the graph-test harness."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "msg_probe = rbt_tools.msg_probe:main",
            "throughput = rbt_tools.throughput:main",
            "foxglove_bridge = rbt_tools.foxglove_bridge:main",
            "foxglove_layout = rbt_tools.foxglove_layout:main",
            "per_sample = rbt_tools.per_sample_cli:main",
        ],
    },
)
