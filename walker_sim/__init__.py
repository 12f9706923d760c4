"""walker_sim: walker models, the 1 ms simulator core, and the simulator node.

The models and the simulator core are pure numpy; only the ``*_node`` modules
import rclpy.
"""
