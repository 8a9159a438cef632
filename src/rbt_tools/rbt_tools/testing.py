"""Graph-test harness: start nodes as processes, wait on graph conditions, stop them cleanly.

Used by every test that runs ROS 2 processes. Nodes are started exactly as users start them,
through ``scripts/ros2run.sh <pkg> <exe>`` (the ``ros2 run`` stand-in), in their own process
group, with their output in a log file per node. Waiting is done on graph conditions (publisher
or subscriber matched, first message received) with timeouts, never with sleeps. Stopping sends
SIGINT, then SIGTERM, then SIGKILL to the whole process group, so no orphan survives a test.

The environment (private ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) is set
by ``tests/conftest.py`` for the whole test run and inherited by every process started here.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[3]
ROS2RUN = REPO_ROOT / "scripts" / "ros2run.sh"

#: Default time allowed for a node to react to SIGINT before SIGTERM, then SIGKILL [s].
STOP_GRACE_S = 5.0
#: Fast DDS shared-memory files live here (segments and port lock files).
SHM_DIR = Path("/dev/shm")
SHM_PREFIXES = ("fastrtps_", "fastdds_", "sem.fastrtps_", "sem.fastdds_")


class HarnessError(RuntimeError):
    """A graph condition was not met in time, or a process misbehaved."""


@dataclass
class NodeProcess:
    """A node running as a subprocess (its own process group), logging to ``log_path``."""

    package: str
    executable: str
    args: list[str]
    log_path: Path
    popen: subprocess.Popen[bytes]
    stop_signals: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def log(self) -> str:
        """Everything the node wrote to stdout and stderr so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def send(self, sig: signal.Signals) -> None:
        """Send ``sig`` to the node's whole process group."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, sig)

    def wait(self, timeout_s: float) -> int | None:
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, grace_s: float = STOP_GRACE_S) -> int:
        """SIGINT, then SIGTERM, then SIGKILL (each after ``grace_s``); returns the exit code.

        The signals that were needed are recorded in ``stop_signals``: a test can assert that a
        node exited on SIGINT alone.
        """
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not self.alive():
                break
            self.stop_signals.append(sig.name)
            self.send(sig)
            if self.wait(grace_s) is not None:
                break
        rc = self.popen.wait(timeout=grace_s)
        # A node may have left children in its group (it should not): kill them too.
        self.send(signal.SIGKILL)
        return rc


def start_node(
    package: str,
    executable: str,
    args: Sequence[str] = (),
    *,
    log_dir: Path,
    namespace: str | None = None,
    parameters: dict[str, Any] | None = None,
    params_file: Path | None = None,
    env: dict[str, str] | None = None,
    name: str | None = None,
) -> NodeProcess:
    """Start ``ros2 run package executable args`` (via scripts/ros2run.sh) as a subprocess.

    ``namespace``, ``parameters`` and ``params_file`` become ``--ros-args`` remappings and
    parameters. The log goes to ``log_dir/<name or executable>.log``.
    """
    argv = [str(ROS2RUN), package, executable, *args]
    ros_args: list[str] = []
    if namespace:
        ros_args += ["-r", f"__ns:={namespace}"]
    if params_file is not None:
        ros_args += ["--params-file", str(params_file)]
    for key, value in (parameters or {}).items():
        ros_args += ["-p", f"{key}:={_param_literal(value)}"]
    if ros_args:
        argv += ["--ros-args", *ros_args]
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name or executable}.log"
    full_env = dict(os.environ)
    full_env.update(env or {})
    full_env.setdefault("PYTHONUNBUFFERED", "1")
    full_env.setdefault("ROS_LOG_DIR", str(log_dir / "ros"))  # the node's ROS log files beside its log
    with log_path.open("ab") as log:
        popen = subprocess.Popen(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=full_env,
            start_new_session=True,
        )
    return NodeProcess(package, executable, list(args), log_path, popen)


def _param_literal(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)


@contextlib.contextmanager
def running(*procs: NodeProcess) -> Iterator[tuple[NodeProcess, ...]]:
    """Context manager that always stops the given processes, even when the test fails."""
    try:
        yield procs
    finally:
        for proc in procs:
            proc.stop()


def wait_until(
    predicate: Callable[[], bool],
    timeout_s: float,
    what: str,
    *,
    poll: Callable[[], None] | None = None,
    poll_period_s: float = 0.02,
) -> None:
    """Wait until ``predicate()`` holds, calling ``poll`` (e.g. spinning) in between.

    Raises HarnessError naming ``what`` on timeout.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return
        if time.monotonic() > deadline:
            raise HarnessError(f"timed out after {timeout_s:.1f} s waiting for {what}")
        if poll is not None:
            poll()
        else:
            time.sleep(poll_period_s)  # polling interval of a condition, not synchronisation


def shm_entries() -> set[str]:
    """Names of the Fast DDS shared-memory files currently in /dev/shm."""
    try:
        return {p.name for p in SHM_DIR.iterdir() if p.name.startswith(SHM_PREFIXES)}
    except FileNotFoundError:
        return set()


def remove_stale_shm(before: set[str]) -> list[str]:
    """Remove Fast DDS shared-memory files created since ``before`` that nobody holds open.

    A SIGKILLed participant cannot remove its segments; Fast DDS would reclaim them only at the
    next start of a participant with the same port. A file is considered stale when no process
    has it open (checked through /proc/*/fd and /proc/*/maps).
    """
    new = shm_entries() - before
    if not new:
        return []
    in_use: set[str] = set()
    for proc_dir in Path("/proc").iterdir():
        if not proc_dir.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            for fd in (proc_dir / "fd").iterdir():
                with contextlib.suppress(OSError):
                    target = os.readlink(fd)
                    if target.startswith(str(SHM_DIR)):
                        in_use.add(Path(target).name)
        with contextlib.suppress(OSError):
            for line in (proc_dir / "maps").read_text().splitlines():
                if str(SHM_DIR) in line:
                    in_use.add(Path(line.split()[-1]).name)
    removed = []
    for name in sorted(new - in_use):
        with contextlib.suppress(OSError):
            (SHM_DIR / name).unlink()
            removed.append(name)
    return removed


class GraphProbe:
    """An in-process rclpy node with its own Context and executor, for observing the graph.

    Each probe owns its context (rclpy test style), so probes never share global state.
    """

    def __init__(self, name: str = "rbt_probe", namespace: str = "/") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_once(self, timeout_s: float = 0.02) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Spin until ``predicate()`` holds or ``timeout_s`` passes (HarnessError)."""
        wait_until(predicate, timeout_s, what, poll=self.spin_once)

    def wait_for_publisher(self, topic: str, timeout_s: float = 20.0, count: int = 1) -> None:
        self.wait_for(lambda: self.node.count_publishers(topic) >= count, timeout_s, f"{count} publisher(s) on {topic}")

    def wait_for_subscriber(self, topic: str, timeout_s: float = 20.0, count: int = 1) -> None:
        self.wait_for(
            lambda: self.node.count_subscribers(topic) >= count,
            timeout_s,
            f"{count} subscriber(s) on {topic}",
        )

    def wait_for_node(self, node_name: str, timeout_s: float = 20.0) -> None:
        def present() -> bool:
            return any(n == node_name for n, _ns in self.node.get_node_names_and_namespaces())

        self.wait_for(present, timeout_s, f"node {node_name}")

    def collect(self, topic: str, msg_type: Any, qos: Any = None) -> list[Any]:
        """Subscribe to ``topic`` and return the list that received messages are appended to."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        if qos is None:
            qos = QoSProfile(
                depth=1000,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.VOLATILE,
            )
        received: list[Any] = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def wait_for_messages(self, received: list[Any], count: int, timeout_s: float, what: str) -> None:
        self.wait_for(lambda: len(received) >= count, timeout_s, f"{count} message(s) on {what}")

    def call(self, srv_type: Any, name: str, request: Any, timeout_s: float = 10.0) -> Any:
        """Call a service and return its response (HarnessError on timeout)."""
        client = self.node.create_client(srv_type, name)
        try:
            self.wait_for(client.service_is_ready, timeout_s, f"service {name}")
            future = client.call_async(request)
            self.wait_for(future.done, timeout_s, f"response of {name}")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)

    def __enter__(self) -> GraphProbe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
