"""Geometry: the compiled distance kernels of the robot–obstacle and self-collision pair table."""
