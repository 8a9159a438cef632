"""Install script of rbt_sim_plant (ament_python)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "rbt_sim_plant"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config/plant", glob("config/plant/*.yaml")),
        ("share/" + package_name + "/scenarios", glob("scenarios/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rbt developers",
    maintainer_email="rbt@example.org",
    description=(
        "Simulated roller brake tester: motor, gearbox, rollers, wheel, tire and sensors; "
        "live node and offline batch."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_plant = rbt_sim_plant.ros.sim_plant_node:main",
            "simulate = rbt_sim_plant.offline.simulate_cli:main",
            "plc_emulator = rbt_sim_plant.emulator.plc_emulator:main",
            "plc_bench = rbt_sim_plant.ros.bench_node:main",
        ],
    },
)
