"""walker_dp_controller: DP solver, policy tables and the controller node.

Everything but ``node.py`` is pure Python/numpy and never imports rclpy.
"""
