"""Describing a scene: the builder, materials and their pair table, the drum, scene files and their checks."""
