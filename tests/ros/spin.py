"""`spin(node)` for the tests' helper processes: rclpy.spin that a SIGINT always ends.

rclpy.spin waits without a timeout, and a SIGINT that arrives as its wait begins can be lost:
the process then runs until killed (seen about 1 time in 10 with a peer stopped at a random
moment; a test's teardown waited 30 s for it, then aborted it). Waiting 0.1 s at a time lets
the KeyboardInterrupt out within a wait, or ends the loop once the context is shut down.
"""

from __future__ import annotations

import rclpy
from rclpy.node import Node


def spin(node: Node) -> None:
    while rclpy.ok(context=node.context):
        rclpy.spin_once(node, timeout_sec=0.1)
