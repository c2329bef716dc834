"""ROS 2 nodes; each module has a main() and a console_scripts entry."""
