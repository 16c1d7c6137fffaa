"""Interface profiles: how scene data binds to the names in a student's program (std140 blocks, uniforms).

`profiles` is the façade other packages import from. Underneath: `vocabulary` (the quantities a profile maps),
`files` (profile TOML validated with pydantic, `Profile`), `introspect` (what a linked program declares),
`binder` (matching a program against a profile, writing scene data), `std140` (block layout and packing).
"""
