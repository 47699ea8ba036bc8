"""SPSP and TRANSFER swarm policies: networks, PPO training, evaluation and the policy node.

Everything but the node modules runs in a plain venv without ROS.
"""

__version__ = "0.1.0"
