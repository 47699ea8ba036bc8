"""The ROS 2 nodes of spsp_sim: thin layers over the ROS-free modules beside them."""
