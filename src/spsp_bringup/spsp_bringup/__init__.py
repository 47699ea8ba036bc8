"""Bringing a swarm up: the launcher (`ros2 run spsp_bringup swarm`) and the demo."""
