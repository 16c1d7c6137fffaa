"""Package data: scenes, assignments, profiles, shaders (read through grader.core.resources)."""
