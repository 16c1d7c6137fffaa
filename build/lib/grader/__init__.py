"""Shader grading service: renders student GLSL next to reference lighting models and compares them."""

__version__ = "0.1.0"
