"""Pure-Python core of AnnotateAnything: no ROS imports anywhere in this package.

Stage algorithms take numpy arrays and frozen dataclasses and return result
objects; the ROS nodes convert messages to and from these types.
"""
