"""tvc_autopilot_node: the pitch and yaw nozzle references (step, point-to-point, sine, chirp)
with rate and acceleration for the feed-forward."""
