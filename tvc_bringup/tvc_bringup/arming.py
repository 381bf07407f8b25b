"""The arming client of a run: ``<namespace>/tvc_controller/arm`` called until the controller
accepts (its sensors must be live and a reference in), on an rclpy context of its own; and,
while it has not, scenario time 0 postponed on every node that keeps it, so that a realtime
scenario never begins before the controller drives."""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Callable

from tvc_core.timing import postponed_epoch_ns

__all__ = ['arm_controller', 'ScenarioStart']

# an attempt to arm waits this long for its answer before the next look at the clock
_ATTEMPT_S = 0.25


@dataclass
class ScenarioStart:
    """Scenario time 0 of a realtime run (``epoch_ns``) and the nodes that keep it: while the
    controller is not armed ``lead_ns`` before it, it is moved ``step_ns`` ahead (by whole
    ``grid_ns``, so no loop's timer changes phase): ``on_move(epoch_ns)`` first (the parameter
    files a node not yet started reads), then each of ``nodes`` through its ``epoch_ns``
    parameter as soon as its parameter service is there. ``postponed_ns`` adds the moves up."""

    epoch_ns: int
    grid_ns: int
    nodes: tuple[str, ...]
    on_move: Callable[[int], None] = lambda epoch_ns: None
    lead_ns: int = 600_000_000       # more than one pass of the arming loop
    step_ns: int = 1_000_000_000
    postponed_ns: int = 0


def arm_controller(deadline_s: float, alive=lambda: True, namespace: str = '',
                   start: ScenarioStart | None = None) -> str:
    """Call <namespace>/tvc_controller/arm until it succeeds (the sensors must be live) or time
    runs out; '' on success, else the last refusal. With ``start``, the scenario's time 0 is
    postponed whenever it comes within ``start.lead_ns`` unarmed (a node that refuses ends the
    attempt with its reason). Runs its own rclpy context."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from std_srvs.srv import SetBool
    from tvc_ros.runner import ros_environment
    ros_environment()
    ctx = rclpy.Context()
    # tvc hil keeps its own SIGINT/SIGTERM handlers (it stops the children in order)
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('_tvc_hil_arm', context=ctx, enable_rosout=False,
                             start_parameter_services=False)
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    service = f'{namespace}/tvc_controller/arm'
    reason = f'the controller offers no {service} service'
    try:
        client = node.create_client(SetBool, service)
        # made now, so that they are discovered while the controller is being armed
        epoch_clients = _epoch_clients(node, namespace, start.nodes) if start else {}
        synced: set[str] = set()      # the nodes known to hold start.epoch_ns
        armed = False
        end = time.monotonic() + deadline_s
        future = None
        while time.monotonic() < end and alive():
            if start is not None:
                if time.time_ns() > start.epoch_ns - start.lead_ns:
                    new = postponed_epoch_ns(start.epoch_ns, time.time_ns() + start.step_ns,
                                             start.grid_ns)
                    start.on_move(new)
                    start.postponed_ns += new - start.epoch_ns
                    start.epoch_ns = new
                    synced.clear()
                why = _sync_epoch(executor, epoch_clients, start.epoch_ns, synced)
                if why:
                    return f'scenario time 0 could not be postponed: {why}'
            if armed:
                if len(synced) == len(epoch_clients):
                    return ''         # armed, and every node holds the one time 0
                time.sleep(0.05)
                continue
            if not client.wait_for_service(timeout_sec=0.1):
                continue
            if future is None:
                future = client.call_async(SetBool.Request(data=True))
            executor.spin_until_future_complete(future, timeout_sec=_ATTEMPT_S)
            if not future.done():
                continue              # the answer may still come; the clock is looked at
            result, future = future.result(), None
            armed = result is not None and result.success
            if not armed:
                reason = result.message if result is not None else 'no answer'
                time.sleep(0.1)
        if armed:
            missing = ', '.join(sorted(set(epoch_clients) - synced))
            return f'no parameter service of {missing} to give scenario time 0 to'
        return reason
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def _epoch_clients(node, namespace: str, names) -> dict:
    from rcl_interfaces.srv import SetParameters
    return {name: node.create_client(SetParameters, f'{namespace}/{name}/set_parameters')
            for name in names}


def _sync_epoch(executor, clients: dict, epoch_ns: int, synced: set) -> str:
    """Give ``epoch_ns`` to every node of ``clients`` not in ``synced`` whose parameter service
    is there (a node that read it from its file takes it as no change); '' unless one refused
    it or did not answer, then why."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    request = SetParameters.Request(
        parameters=[Parameter('epoch_ns', Parameter.Type.INTEGER, epoch_ns).to_parameter_msg()])
    futures = {name: client.call_async(request) for name, client in clients.items()
               if name not in synced and client.service_is_ready()}
    limit = time.monotonic() + 2.0
    for name, future in futures.items():
        executor.spin_until_future_complete(future, timeout_sec=max(0.0,
                                                                    limit - time.monotonic()))
        result = future.result() if future.done() else None
        if result is None:
            return f'{name} did not answer'
        if not result.results[0].successful:
            return f'{name}: {result.results[0].reason}'
        synced.add(name)
    return ''
