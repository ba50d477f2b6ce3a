"""Stimulus geometry (plain numpy) and the moderngl flat-shading renderer."""
