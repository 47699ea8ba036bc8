"""The ROS layer every spsp node shares: topic names, QoS, message conversion, node lifecycle.

It knows messages and rclpy, and nothing of the learning core: the nodes join the two.
"""
