"""Thin ROS helpers shared by the nodes: conversions, QoS, bag recording."""
