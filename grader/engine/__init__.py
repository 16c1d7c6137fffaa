"""The GL engine: the one context factory, the shader loader, meshes, rendering, the float64 oracle, the one raw-GL
(ctypes) loader, and the GL state of a sandbox worker."""
