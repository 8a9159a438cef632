"""``session_plant``: the simulator's ``sim_plant`` node plus the scripted vehicle of a session.

A session tests one wheel several times with different brake inputs (the paper's 100 %, 25 % and
2.5 % cases, then an inspection test), but ``sim_plant`` holds one scenario's brake profile for its
whole life and cannot release the brake. This node is ``rbt_sim_plant``'s ``SimPlantNode`` unchanged
(same topics, services, parameters, faults), with two additions for the simulated driver's foot:

* parameter ``brake_scenario`` (string, settable at run time): take the brake profile of that
  scenario (name or path; e.g. ``paper_25``) for the next ``sim/start_brake``; selecting one
  releases the brake;
* service ``sim/release_brake`` (std_srvs/Trigger): brake torque 0 from the next sample on.

It is a stop-gap until ``sim_plant`` offers the same (see the rbt_driver README: requested
change); it uses only ``PlantSimulator.scenario`` and ``PlantSimulator.start_brake`` of the core.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import rclpy
from rbt_sim_plant.core.errors import ScenarioError
from rbt_sim_plant.core.scenario import load_scenario
from rbt_sim_plant.ros.sim_plant_node import SimPlantNode
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from std_srvs.srv import Trigger


class SessionPlantNode(SimPlantNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.declare_parameter("brake_scenario", "", ParameterDescriptor(
            description="scenario whose brake profile the next sim/start_brake applies ('' = the node's scenario)"))
        self.add_on_set_parameters_callback(self._on_params)
        self.create_service(Trigger, "sim/release_brake", self._on_release)
        initial = str(self.get_parameter("brake_scenario").value)
        if initial:
            self._select(initial)

    @property
    def _plant(self) -> Any:
        return self._sim  # SimPlantNode's simulator (PlantSimulator)

    def _select(self, name: str) -> str:
        sc = load_scenario(name)
        sim = self._plant
        sim.scenario = dataclasses.replace(sim.scenario, brake=sc.brake)
        sim.start_brake(math.inf)  # released: the profile starts with the next sim/start_brake
        return f"brake profile of {sc.name!r} selected ({sc.brake.kind}); brake released"

    def _on_params(self, params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name == "brake_scenario" and p.value:
                try:
                    msg = self._select(str(p.value))
                except ScenarioError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                self.get_logger().info(msg)
        return SetParametersResult(successful=True)

    def _on_release(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        del req
        self._plant.start_brake(math.inf)
        res.success, res.message = True, f"brake released at t = {self._plant.time_s:.3f} s"
        self.get_logger().info(res.message)
        return res


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node: SessionPlantNode | None = None
    try:
        node = SessionPlantNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # a block timer that was running when SIGINT/SIGTERM shut the context down fails to publish
        # (RCLError "publisher's context is invalid"): that is the shutdown, not an error
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            st = node.timing_stats()
            print(f"[session_plant] block timing: {st['blocks']:.0f} blocks, lateness p50 "
                  f"{st['p50_s'] * 1e3:.3f} ms, p99 {st['p99_s'] * 1e3:.3f} ms, max "
                  f"{st.get('max_s', float('nan')) * 1e3:.1f} ms", file=sys.stderr)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
