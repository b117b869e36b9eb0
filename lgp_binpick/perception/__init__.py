"""Perception: GR-ConvNet grasp detection from the overhead depth camera, its data and training."""
