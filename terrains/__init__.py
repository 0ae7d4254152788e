"""Terrain types and the terrain generator (attached to the simulation through MjSpec)."""
