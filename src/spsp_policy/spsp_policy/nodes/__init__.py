"""The ROS 2 nodes of spsp_policy: thin layers over the ROS-free modules beside them."""
