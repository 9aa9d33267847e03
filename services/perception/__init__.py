"""Perception: the T-shirt's point cloud and its ESF and VFH shape descriptors from the RGB-D stream."""
