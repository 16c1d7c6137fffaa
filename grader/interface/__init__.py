"""Interface profiles: how scene data binds to the names in a student's program (std140 blocks, uniforms)."""
