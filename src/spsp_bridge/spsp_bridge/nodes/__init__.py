"""The ROS 2 nodes of spsp_bridge: thin layers over the ROS-free modules beside them."""
