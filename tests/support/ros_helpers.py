"""Test-side access to the shared ROS client (``tp_gmm_nodes.ros_client``)."""
from tp_gmm_nodes.ros_client import BEST_EFFORT, LATCHED, RELIABLE, Collected, RosClient, wait_for  # noqa: F401
