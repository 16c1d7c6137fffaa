"""Interface profiles: how scene data reaches a student's shader.

A profile is a TOML file (built-in ones live in `profiles/`, see docs/profiles.md) that maps the names in
a student's program -- vertex inputs, the fragment output, plain uniforms, struct members, array elements
and std140 uniform-block members -- to a fixed vocabulary of *quantities* (`VOCABULARY`): matrices, eye
position, light and material terms, each with a GLSL type and a space.

    profile = load_profile("pv227")                     # built-in name, or a path to a .toml file
    binder = profile.binder(ctx, program, vertex_source=vs, fragment_source=fs)   # checks the program
    binder.bind_scene(scene, size)                      # per frame: camera, lights
    renderer.draw_objects(scene, program, binder, attributes=profile.attribute_names)  # per object
    binder.release()

`Profile.binder` checks the linked program against the profile and raises `ProfileError` listing every
problem: a missing input or output, a missing or differently laid out uniform block, a uniform whose type
does not match its quantity, and a uniform (or block, or input) the profile does not know. A uniform the
profile knows but the program does not use is fine (compilers drop unused ones).

Sources are optional but recommended: the compiler also drops inputs, outputs and blocks that are declared
but unused, and only the source can tell "declared but unused" (fine) from "missing" (an error). Without
sources a missing normal input or block is reported only when the program has an unknown one instead (a
misspelt name); a missing position input or output is always reported.

This module is the façade other packages import from; the parts live in grader.interface: `vocabulary` (the
quantities), `files` (profile files, validated with pydantic, and `Profile`), `introspect` (what a linked
program declares, via GL program-interface queries) and `binder` (matching a program, writing scene data).
"""

from __future__ import annotations

from grader.interface.binder import CLOSE_NAME_CUTOFF, Binder, ProgramMatch, close_names
from grader.interface.files import (
    DEFAULT_PROFILE,
    PROFILES_DIR,
    ROLES,
    AttributeSpec,
    BlockLeaf,
    BlockSpec,
    MemberSpec,
    OutputSpec,
    Profile,
    ProfileError,
    ProfileFile,
    UniformSpec,
    builtin_profile_paths,
    load_profile,
    load_profile_file,
    parse_profile,
    profiles_that_bind,
)
from grader.interface.introspect import glsl_type_name
from grader.interface.vocabulary import MAX_LIGHTS, VOCABULARY, FrameContext, ObjectContext, Quantity

__all__ = ["VOCABULARY", "Quantity", "FrameContext", "ObjectContext", "MAX_LIGHTS", "Profile", "ProfileError",
           "ProfileFile", "AttributeSpec", "OutputSpec", "UniformSpec", "MemberSpec", "BlockLeaf", "BlockSpec",
           "ROLES", "Binder", "ProgramMatch", "load_profile", "load_profile_file", "parse_profile",
           "profiles_that_bind", "close_names", "CLOSE_NAME_CUTOFF", "builtin_profile_paths", "glsl_type_name",
           "DEFAULT_PROFILE", "PROFILES_DIR"]
