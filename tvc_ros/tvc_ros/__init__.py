"""ROS 2 adapters shared by the tvc-hil nodes (the science lives in tvc_core)."""
