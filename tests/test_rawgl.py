"""grader.engine.rawgl: the one place raw GL entry points are loaded through ctypes."""

from __future__ import annotations

import ctypes
from pathlib import Path

import pytest

import grader
from grader.engine import rawgl


def test_functions_come_typed_and_callable(gl):
    get_error, create_program, delete_program = rawgl.gl_functions(gl, "glGetError", "glCreateProgram",
                                                                   "glDeleteProgram")
    assert get_error.restype is ctypes.c_uint
    program = create_program()
    assert program > 0 and get_error() == 0
    delete_program(program)
    assert get_error() == 0
    with pytest.raises(ctypes.ArgumentError):  # the signature is checked by ctypes, not by the driver
        delete_program("not a GL name")


def test_a_function_without_a_signature_is_refused(gl):
    with pytest.raises(KeyError, match="no signature for glDrawArrays"):
        rawgl.gl_functions(gl, "glDrawArrays")


def test_rawgl_is_the_only_ctypes_gl_loader():
    """No other module loads GL pointers itself (compiler and profiles ask rawgl)."""
    package = Path(grader.__file__).parent
    loaders = sorted(str(path.relative_to(package)) for path in package.rglob("*.py")
                     if "_context.load" in (text := path.read_text()) or "CFUNCTYPE" in text)
    assert loaders == ["engine/rawgl.py"]
