"""std140 layout of uniform blocks (OpenGL 4.5 core spec, section 7.6.2.2), computed on the CPU.

Rules, as GLSL's std140 defines them (N = 4 bytes):
- a scalar (float, int, uint, bool) has size and alignment N; vec2 2N / 2N; vec3 size 3N but alignment 4N;
  vec4 4N / 4N. So a float that follows a vec3 fills the vec3's fourth slot.
- an array's element stride is the element's size rounded up to a multiple of 16 (vec4), and the array is
  aligned to 16: `float a[3]` takes 48 bytes.
- a column-major matCxR is an array of C column vectors of R floats: every column is padded to a vec4,
  so mat3 is 48 bytes and mat4 64.
- a struct is aligned to its largest member's alignment rounded up to 16, and its size is rounded up to
  that alignment (so an array of structs has a stride that is a multiple of 16, and the member after a
  struct starts on a 16-byte boundary).
- the block's size is the end of its last member (drivers may round it up to 16; Mesa does).

`layout(members, structs)` returns the fields with offsets; `leaves(fields)` flattens them the way
`glGetProgramResource*` names block members (`lights[3].position`, `weights[0]` with an array size), and
`pack(...)` writes values into a buffer image.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

#: scalar kind per GLSL basic type: (kind, columns, rows); kind is "f", "i", "u" or "b".
BASIC_TYPES: dict[str, tuple[str, int, int]] = {}
for _kind, _prefix, _scalar in (("f", "", "float"), ("i", "i", "int"), ("u", "u", "uint"), ("b", "b", "bool")):
    BASIC_TYPES[_scalar] = (_kind, 1, 1)
    for _n in (2, 3, 4):
        BASIC_TYPES[f"{_prefix}vec{_n}"] = (_kind, 1, _n)
for _c in (2, 3, 4):
    BASIC_TYPES[f"mat{_c}"] = ("f", _c, _c)
    for _r in (2, 3, 4):
        BASIC_TYPES[f"mat{_c}x{_r}"] = ("f", _c, _r)

_TYPE_RE = re.compile(r"^\s*([A-Za-z_]\w*)\s*(?:\[\s*(\d+)\s*\])?\s*$")


class LayoutError(ValueError):
    """A type the layout cannot place (unknown name, zero-length array, recursive struct)."""


def parse_type(text: str) -> tuple[str, int | None]:
    """`"PhongLight[8]"` -> ("PhongLight", 8); `"vec3"` -> ("vec3", None)."""
    m = _TYPE_RE.match(text)
    if not m:
        raise LayoutError(f"malformed type '{text}': expected a GLSL type name, optionally with [N]")
    base, count = m.group(1), m.group(2)
    if count is not None and int(count) < 1:
        raise LayoutError(f"array size in '{text}' must be at least 1")
    return base, None if count is None else int(count)


def _round_up(x: int, a: int) -> int:
    return (x + a - 1) // a * a


@dataclass(frozen=True)
class Field:
    """One member of a block or struct, placed: `offset` from the start of its parent."""

    name: str
    type: str                 # base type name (basic type or struct name), without the array suffix
    array: int | None         # element count, None if not an array
    offset: int
    size: int                 # bytes the member occupies (all elements, with padding)
    align: int
    stride: int               # array stride (element size with padding); for non-arrays, the size
    members: tuple[Field, ...] = ()  # for structs, offsets relative to the struct

    @property
    def is_struct(self) -> bool:
        return self.type not in BASIC_TYPES

    @property
    def decl(self) -> str:
        return f"{self.type} {self.name}" + ("" if self.array is None else f"[{self.array}]")


def _basic_size_align(name: str) -> tuple[int, int]:
    _, cols, rows = BASIC_TYPES[name]
    if cols > 1:  # matrix: array of `cols` column vectors, each padded to a vec4
        return 16 * cols, 16
    return 4 * rows, {1: 4, 2: 8, 3: 16, 4: 16}[rows]


def _place(members: Sequence[tuple[str, str]], structs: Mapping[str, Sequence[tuple[str, str]]],
           seen: tuple[str, ...]) -> tuple[list[Field], int, int]:
    """Fields, end offset and alignment of a member list (a block body or a struct)."""
    out: list[Field] = []
    offset, max_align = 0, 4
    for type_text, name in members:
        base, count = parse_type(type_text)
        sub: tuple[Field, ...] = ()
        if base in BASIC_TYPES:
            size, align = _basic_size_align(base)
        elif base in structs:
            if base in seen:
                raise LayoutError(f"struct '{base}' contains itself")
            fields, end, inner_align = _place(structs[base], structs, (*seen, base))
            align = _round_up(inner_align, 16)
            size = _round_up(end, align)
            sub = tuple(fields)
        else:
            raise LayoutError(f"unknown type '{base}' (not a GLSL basic type nor a declared struct)")
        if count is not None:
            align = _round_up(align, 16)
            stride = _round_up(size, align)
            total = stride * count
        else:
            stride = total = size
        offset = _round_up(offset, align)
        out.append(Field(name, base, count, offset, total, align, stride, sub))
        offset += total
        max_align = max(max_align, align)
    return out, offset, max_align


def layout(members: Sequence[tuple[str, str]], structs: Mapping[str, Sequence[tuple[str, str]]] | None = None
           ) -> tuple[list[Field], int]:
    """std140 fields of a block body given as (type, name) pairs, and the block's size (end of the last
    member). `structs` maps struct names to their (type, name) members."""
    fields, end, _ = _place(members, structs or {}, ())
    return fields, end


@dataclass(frozen=True)
class Leaf:
    """A basic-typed block member as GL introspection names it, with its absolute offset."""

    path: str          # e.g. "lights[3].position" or "weights[0]" (arrays of basic types keep "[0]")
    type: str          # basic type
    offset: int
    array: int         # element count (1 if not an array)
    array_stride: int  # 0 if not an array
    matrix_stride: int  # 16 for matrices, 0 otherwise
    field_path: tuple[tuple[str, int | None], ...]  # ((member name, element index or None), ...) to here


def leaves(fields: Sequence[Field], base_offset: int = 0, prefix: str = "",
           field_path: tuple = ()) -> list[Leaf]:
    out: list[Leaf] = []
    for f in fields:
        name = f"{prefix}{f.name}"
        if f.is_struct:
            for k in range(f.array or 1):
                elem = f"{name}[{k}]" if f.array is not None else name
                out += leaves(f.members, base_offset + f.offset + k * f.stride, elem + ".",
                              (*field_path, (f.name, k if f.array is not None else None)))
        else:
            _, cols, _ = BASIC_TYPES[f.type]
            out.append(Leaf(name + ("[0]" if f.array is not None else ""), f.type, base_offset + f.offset,
                            f.array or 1, f.stride if f.array is not None else 0, 16 if cols > 1 else 0,
                            (*field_path, (f.name, None))))
    return out


def block_size(end: int) -> int:
    """The size Mesa reports for a block whose last member ends at `end` (rounded up to a vec4)."""
    return _round_up(end, 16)


def encode(type_name: str, value) -> np.ndarray:
    """`value` (a scalar, vector or matrix as rows x columns, i.e. numpy's M[row, col]) as the 16-byte
    padded std140 image of one element: returns a float32/int32/uint32 array of 4 * columns words with
    columns first (column-major)."""
    kind, cols, rows = BASIC_TYPES[type_name]
    dtype = {"f": np.float32, "i": np.int32, "u": np.uint32, "b": np.int32}[kind]
    arr = np.asarray(value, dtype=np.float64)
    if cols > 1:
        arr = arr.reshape(rows, cols)
        words = np.zeros((cols, 4), dtype=np.float64)
        words[:, :rows] = arr.T
    else:
        words = np.zeros((1, 4), dtype=np.float64)
        words[0, :rows] = arr.ravel()[:rows] if arr.ndim else arr
    if kind == "b":
        words = (words != 0).astype(np.float64)
    return words.astype(dtype).ravel()


def element_bytes(type_name: str) -> int:
    """Bytes of one element's meaningful data (without trailing padding) in std140."""
    _, cols, rows = BASIC_TYPES[type_name]
    return 16 * (cols - 1) + 4 * rows if cols > 1 else 4 * rows


def pack(size: int, items: Sequence[tuple[Leaf, Sequence]]) -> bytes:
    """A buffer image of `size` bytes: for each (leaf, [value per element]) the values at their offsets;
    everything else (padding, members without values) is zero."""
    buf = bytearray(size)
    for leaf, values in items:
        for k, value in enumerate(values):
            if value is None:
                continue
            data = encode(leaf.type, value).tobytes()
            n = element_bytes(leaf.type)
            at = leaf.offset + k * leaf.array_stride
            buf[at:at + n] = data[:n]  # the last column's (or vector's) padding is left alone
    return bytes(buf)


def declaration(name: str, fields: Sequence[Field], *, binding: int | None = None,
                structs: Mapping[str, Sequence[tuple[str, str]]] | None = None) -> str:
    """GLSL text declaring the block (and the structs it uses), for error messages and docs."""
    used: list[str] = []

    def collect(fs: Sequence[Field]) -> None:
        for f in fs:
            if f.is_struct:
                collect(f.members)
                if f.type not in used:
                    used.append(f.type)

    collect(fields)
    lines = []
    for s in used:
        members = "; ".join(f"{t} {n}" for t, n in (structs or {}).get(s, ()))
        lines.append(f"struct {s} {{ {members}; }};")
    qual = "std140" + ("" if binding is None else f", binding = {binding}")
    lines.append(f"layout({qual}) uniform {name} {{ " + " ".join(f"{f.decl};" for f in fields) + " };")
    return "\n".join(lines)
