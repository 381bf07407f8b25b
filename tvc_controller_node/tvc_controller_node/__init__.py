"""tvc_controller_node: the sliding-mode controller (and PID baseline) of both TVC channels,
at a fixed rate, with reference guard, sensor supervision and arming."""
