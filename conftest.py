"""Test-run environment for every test of the workspace (src/*/test and tests/).

Each test run gets a private ROS_DOMAIN_ID and localhost-only discovery before anything imports
rclpy, so parallel runs and other machines never cross-talk. Fixtures for graph tests live here
so that package tests and workspace tests share them.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent


def _private_domain_id() -> int:
    # 1..100 (Fast DDS allows 0..232 with default ports; stay in the common range), from the pid
    # so that two concurrent runs on one machine get different domains.
    return (os.getpid() % 100) + 1


def pytest_configure(config: pytest.Config) -> None:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    # ROS log files of the test run's in-process nodes (probes) outside ~/.ros/log; started nodes
    # log beside their own log file (rbt_tools.testing.start_node)
    os.environ.setdefault("ROS_LOG_DIR", str(Path(tempfile.gettempdir()) / f"rbt-test-ros-log-{os.getuid()}"))
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # Before any participant exists in this process: faster discovery on localhost (the file says why).
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(REPO_ROOT / "config" / "fastdds_localhost.xml"))
    if "RBT_TEST_DOMAIN_ID" in os.environ:
        os.environ["ROS_DOMAIN_ID"] = os.environ["RBT_TEST_DOMAIN_ID"]
    else:
        os.environ["ROS_DOMAIN_ID"] = str(_private_domain_id())


@pytest.fixture(scope="session")
def workspace_built() -> Path:
    """The install/ tree; graph tests fail (not skip) when the workspace was not built."""
    install = REPO_ROOT / "install"
    if not (install / "setup.bash").is_file():
        pytest.fail("the workspace is not built: run scripts/setup.sh (scripts/test.sh does it)")
    return install


@pytest.fixture(scope="session")
def shm_guard() -> Iterator[None]:
    """Removes Fast DDS shared-memory files that killed processes of this run left behind."""
    from rbt_tools.testing import remove_stale_shm, shm_entries

    before = shm_entries()
    yield
    remove_stale_shm(before)


@pytest.fixture
def node_logs(tmp_path: Path) -> Path:
    """Folder for the per-node log files of one test."""
    path = tmp_path / "node-logs"
    path.mkdir()
    return path


@pytest.fixture
def probe(workspace_built: Path, shm_guard: None) -> Iterator[object]:
    """An in-process GraphProbe with its own rclpy Context."""
    from rbt_tools.testing import GraphProbe

    p = GraphProbe(name=f"test_probe_{os.getpid()}")
    try:
        yield p
    finally:
        p.close()
