"""What a linked GL program declares: its active inputs, outputs, uniforms and uniform blocks.

moderngl lists a program's attributes, uniforms and blocks; `ProgramInterface` adds the GL 4.3
program-interface queries it does not expose (fragment outputs, block member offsets and strides) through
grader.engine.rawgl. `declares` reads a shader's source for what the compiler dropped as unused.
"""

from __future__ import annotations

import ctypes
import re
from collections.abc import Sequence

import moderngl

from grader.engine.rawgl import gl_functions

_GL_TYPES = {
    0x1406: "float", 0x8B50: "vec2", 0x8B51: "vec3", 0x8B52: "vec4",
    0x1404: "int", 0x8B53: "ivec2", 0x8B54: "ivec3", 0x8B55: "ivec4",
    0x1405: "uint", 0x8DC6: "uvec2", 0x8DC7: "uvec3", 0x8DC8: "uvec4",
    0x8B56: "bool", 0x8B57: "bvec2", 0x8B58: "bvec3", 0x8B59: "bvec4",
    0x8B5A: "mat2", 0x8B5B: "mat3", 0x8B5C: "mat4",
    0x8B65: "mat2x3", 0x8B66: "mat2x4", 0x8B67: "mat3x2", 0x8B68: "mat3x4", 0x8B69: "mat4x2", 0x8B6A: "mat4x3",
    0x140A: "double", 0x8FFC: "dvec2", 0x8FFD: "dvec3", 0x8FFE: "dvec4",
    0x8B5D: "sampler1D", 0x8B5E: "sampler2D", 0x8B5F: "sampler3D", 0x8B60: "samplerCube",
}


def glsl_type_name(gl_type: int) -> str:
    return _GL_TYPES.get(gl_type, f"GL type 0x{gl_type:04X}")


def member_type(member: moderngl.Attribute | moderngl.Uniform) -> str:
    """The GLSL type of an active vertex input or uniform."""
    gl_type: int = member.gl_type  # type: ignore[union-attr]  # moderngl has it; its stubs lack it
    return glsl_type_name(gl_type)


_GL_UNIFORM, _GL_UNIFORM_BLOCK, _GL_PROGRAM_OUTPUT = 0x92E1, 0x92E2, 0x92E4
_GL_ACTIVE_RESOURCES = 0x92F5
_GL_TYPE, _GL_ARRAY_SIZE, _GL_OFFSET, _GL_BLOCK_INDEX = 0x92FA, 0x92FB, 0x92FC, 0x92FD
_GL_ARRAY_STRIDE, _GL_MATRIX_STRIDE, _GL_IS_ROW_MAJOR, _GL_LOCATION = 0x92FE, 0x92FF, 0x9300, 0x930E


class ProgramInterface:
    """GL 4.3 program-interface queries moderngl does not expose (outputs, block member offsets)."""

    def __init__(self, ctx: moderngl.Context, program: moderngl.Program) -> None:
        self._iface, self._name, self._props = gl_functions(
            ctx, "glGetProgramInterfaceiv", "glGetProgramResourceName", "glGetProgramResourceiv")
        self.glo = program.glo
        self._uniforms: list[tuple[str, list[int]]] | None = None  # every uniform's block_members properties

    def resources(self, interface: int, props: Sequence[int]) -> list[tuple[str, list[int]]]:
        count = ctypes.c_int(0)
        self._iface(self.glo, interface, _GL_ACTIVE_RESOURCES, ctypes.byref(count))
        out = []
        for k in range(count.value):
            buf = ctypes.create_string_buffer(1024)
            self._name(self.glo, interface, k, len(buf), None, buf)
            wanted = (ctypes.c_uint * len(props))(*props)
            values = (ctypes.c_int * len(props))()
            self._props(self.glo, interface, k, len(props), wanted, len(props), None, values)
            out.append((buf.value.decode("utf-8", "replace"), list(values)))
        return out

    def outputs(self) -> dict[str, tuple[str, int]]:
        return {n: (glsl_type_name(t), loc) for n, (t, loc)
                in self.resources(_GL_PROGRAM_OUTPUT, [_GL_TYPE, _GL_LOCATION]) if not n.startswith("gl_")}

    def block_members(self, block_index: int) -> dict[str, tuple[str, int, int, int, int, int]]:
        """name -> (type, array size, offset, array stride, matrix stride, row major) of a block's members."""
        if self._uniforms is None:  # queried once for all the blocks (a program has many members, in few blocks)
            self._uniforms = self.resources(_GL_UNIFORM, [_GL_TYPE, _GL_ARRAY_SIZE, _GL_OFFSET, _GL_BLOCK_INDEX,
                                                          _GL_ARRAY_STRIDE, _GL_MATRIX_STRIDE, _GL_IS_ROW_MAJOR])
        out = {}
        for n, (t, size, offset, block, astride, mstride, row_major) in self._uniforms:
            if block == block_index:
                out[n] = (glsl_type_name(t), size, offset, astride, mstride, row_major)
        return out


def strip_comments(text: str) -> str:
    return re.sub(r"//[^\n]*|/\*.*?(?:\*/|\Z)", " ", text, flags=re.S)


def declares(source: str | None, kind: str, name: str) -> bool:
    """Whether GLSL `source` declares an input/output/uniform block `name` (it may be unused)."""
    if source is None:
        return False
    text = strip_comments(source)
    n = re.escape(name)
    pattern = {"in": rf"\bin\b[^;{{}}]*\b{n}\s*;", "out": rf"\bout\b[^;{{}}]*\b{n}\s*(?:\[[^\]]*\])?\s*;",
               "block": rf"\buniform\s+{n}\s*\{{"}[kind]
    return re.search(pattern, text) is not None
