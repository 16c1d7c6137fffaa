"""Echoing client text back safely (in error messages)."""

from __future__ import annotations


def shown(value: object, limit: int = 80) -> str:
    """`value` as printable, encodable text (lone surrogates escaped, control characters escaped), cut short."""
    text = str(value).encode("utf-8", "backslashreplace").decode("utf-8")
    text = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)
    return text if len(text) <= limit else text[: limit - 1] + "…"
