"""The arming client of a run: ``<namespace>/tvc_controller/arm`` called until the controller
accepts (its sensors must be live and a reference in), on an rclpy context of its own."""

from __future__ import annotations

import time

__all__ = ['arm_controller']


def arm_controller(deadline_s: float, alive=lambda: True, namespace: str = '') -> str:
    """Call <namespace>/tvc_controller/arm until it succeeds (the sensors must be live) or time
    runs out; '' on success, else the last refusal. Runs its own rclpy context."""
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
        end = time.monotonic() + deadline_s
        while time.monotonic() < end and alive():
            if not client.wait_for_service(timeout_sec=0.2):
                continue
            future = client.call_async(SetBool.Request(data=True))
            executor.spin_until_future_complete(future, timeout_sec=2.0)
            result = future.result()
            if result is not None and result.success:
                return ''
            reason = result.message if result is not None else 'no answer'
            time.sleep(0.2)
        return reason
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
