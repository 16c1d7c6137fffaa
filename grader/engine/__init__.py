"""The GL engine: the one context factory, the shader loader, meshes, rendering, the float64 oracle."""
