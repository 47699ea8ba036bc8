"""Simulators of the sheep food collection and wolves predation tasks.

The learning core (batched torch simulator, pymunk world, task logic, observations) imports no
ROS; only the node modules do.
"""

__version__ = "0.1.0"
