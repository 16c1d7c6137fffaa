"""Raw GL entry points through ctypes, for what moderngl does not do: the one place they are loaded.

Pointers come from the context's own loader (``ctx.mglo._context.load``, the same ones moderngl uses), and every
function has its C signature here, so a call with wrong arguments fails in ctypes instead of in the driver. Calls go
to the current context, like moderngl's own. Users: grader.engine.compiler (compile and link with every info log,
deleting what it creates) and grader.interface.introspect (GL 4.3 program-interface queries).
"""

from __future__ import annotations

import ctypes
from typing import Any

import moderngl

__all__ = ["SIGNATURES", "gl_functions"]

_u, _i, _P = ctypes.c_uint, ctypes.c_int, ctypes.POINTER

#: name -> (return type, argument types...) of every GL function the grader calls directly.
SIGNATURES: dict[str, tuple[Any, ...]] = {
    # compiling and linking (grader.engine.compiler)
    "glCreateShader": (_u, _u),
    "glShaderSource": (None, _u, _i, _P(ctypes.c_char_p), _P(_i)),
    "glCompileShader": (None, _u),
    "glGetShaderiv": (None, _u, _u, _P(_i)),
    "glGetShaderInfoLog": (None, _u, _i, _P(_i), ctypes.c_char_p),
    "glDeleteShader": (None, _u),
    "glCreateProgram": (_u,),
    "glAttachShader": (None, _u, _u),
    "glLinkProgram": (None, _u),
    "glGetProgramiv": (None, _u, _u, _P(_i)),
    "glGetProgramInfoLog": (None, _u, _i, _P(_i), ctypes.c_char_p),
    "glDeleteProgram": (None, _u),
    "glGetError": (_u,),
    # program-interface queries, GL 4.3 (grader.interface.introspect)
    "glGetProgramInterfaceiv": (None, _u, _u, _u, _P(_i)),
    "glGetProgramResourceName": (None, _u, _u, _u, _i, _P(_i), ctypes.c_char_p),
    "glGetProgramResourceiv": (None, _u, _u, _u, _i, _P(_u), _i, _P(_i), _P(_i)),
}

_PROTOTYPES = {name: ctypes.CFUNCTYPE(restype, *argtypes) for name, (restype, *argtypes) in SIGNATURES.items()}


def gl_functions(ctx: moderngl.Context, *names: str) -> tuple[Any, ...]:
    """The GL functions `names` of `ctx`, as ctypes functions with their signatures, in the order asked.

    KeyError for a name without a signature in `SIGNATURES`; RuntimeError when the context does not provide one.
    """
    load = ctx.mglo._context.load
    out = []
    for name in names:
        if name not in _PROTOTYPES:
            raise KeyError(f"no signature for {name} in grader.engine.rawgl.SIGNATURES")
        address = load(name)
        if not address:
            raise RuntimeError(f"the GL context does not provide {name}")
        out.append(_PROTOTYPES[name](address))
    return tuple(out)
