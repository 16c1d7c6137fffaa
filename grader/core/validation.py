"""pydantic validation errors as (field path, message) pairs, the way every file error names its field."""

from __future__ import annotations

from pydantic import ValidationError

#: pydantic's tags of union members: not part of the field path a user wrote
_UNION_TAGS = ("sphere", "pawn", "plane", "cube", "torus", "inline", "function-after", "tagged-union", "constant",
               "checker", "png")


def field_path(loc: tuple) -> str:
    """`objects[0].mesh.radius` for pydantic's location tuple; "(top level)" for the file itself."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in _UNION_TAGS:
            continue
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def field_messages(err: ValidationError) -> list[tuple[str, str]]:
    """Each problem of `err` as (field path, message), pydantic's "Value error, " prefix dropped."""
    return [(field_path(e["loc"]), e["msg"].removeprefix("Value error, ")) for e in err.errors()]
