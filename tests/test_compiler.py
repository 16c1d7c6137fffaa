"""grader.engine.compiler on the real driver (Mesa llvmpipe through EGL): source limits, log parsing, compiling."""

from __future__ import annotations

import ctypes
import uuid

import moderngl
import pytest

from grader.core.errors import InputError, ShaderError
from grader.engine.compiler import (
    MESA_CORE_GLSL_VERSIONS,
    Diagnostic,
    check_source,
    compile_program,
    compile_stage,
    parse_log,
    parse_moderngl_error,
    supported_glsl_versions,
)

VS = """#version 430 core
in vec3 position;
out vec3 normal;
void main() {
    normal = position;
    gl_Position = vec4(position, 1.0);
}
"""
FS = """#version 430 core
in vec3 normal;
out vec4 color;
uniform vec3 light;
void main() {
    color = vec4(max(dot(normalize(normal), light), 0.0) * vec3(1.0), 1.0);
}
"""
FS_LINE5_SYNTAX = FS.replace("void main() {", "float x = 1.0 2.0;\nvoid main() {")   # line 5
FS_UNDECLARED = FS.replace("normalize(normal)", "normalize(nrm)")                       # line 6
FS_LINK_MISSING = FS.replace("in vec3 normal;", "in vec3 normal;\nin vec3 tangent;").replace("light)", "light + tangent)")
FS_LINK_TYPE = FS.replace("in vec3 normal;", "in vec2 normal;").replace("normalize(normal)", "normalize(vec3(normal, 0))")


def _alive(ctx: moderngl.Context, first: int, last: int) -> list[int]:
    """GL names in [first, last) that are still shader or program objects (Mesa hands out names in order)."""
    load = ctx.mglo._context.load
    is_shader = ctypes.CFUNCTYPE(ctypes.c_ubyte, ctypes.c_uint)(load("glIsShader"))
    is_program = ctypes.CFUNCTYPE(ctypes.c_ubyte, ctypes.c_uint)(load("glIsProgram"))
    return [n for n in range(first, last) if is_shader(n) or is_program(n)]


def _marker(ctx: moderngl.Context) -> int:
    program = ctx.program(vertex_shader=VS, fragment_shader=FS)
    name = program.glo
    program.release()
    return name


# ----------------------------------------------------------------------------------------- compile_program

def test_correct_program_compiles_and_leaves_context_clean(gl):
    program, warnings = compile_program(gl, VS, FS)
    try:
        assert isinstance(program, moderngl.Program)
        assert "light" in program and "position" in program
        assert warnings == []
        assert gl.error == "GL_NO_ERROR"
    finally:
        program.release()


def test_syntax_error_reported_at_line_5_with_source_line(gl):
    with pytest.raises(ShaderError) as err:
        compile_program(gl, VS, FS_LINE5_SYNTAX, fragment_name="student.frag")
    first = err.value.diagnostics[0]
    assert (first.stage, first.line, first.severity) == ("fragment", 5, "error")
    assert first.source_line == "float x = 1.0 2.0;"
    assert first.column == first.source_line.index("2.0") + 1
    assert "syntax error" in first.message
    assert "student.frag:5:" in str(err.value)
    assert gl.error == "GL_NO_ERROR"


def test_undeclared_identifier_has_line_and_column(gl):
    with pytest.raises(ShaderError) as err:
        compile_program(gl, VS, FS_UNDECLARED)
    d = next(d for d in err.value.diagnostics if "nrm" in d.message)
    assert (d.stage, d.line) == ("fragment", 6)
    assert d.column == d.source_line.index("nrm") + 1  # Mesa says 33: it squeezes the 4-space indent to 1
    assert d.message == "`nrm' undeclared"


def test_errors_are_attributed_to_their_stage_and_both_stages_are_reported(gl):
    bad_vs = VS.replace("normal = position;", "normal = positon;")  # line 5
    with pytest.raises(ShaderError) as err:
        compile_program(gl, bad_vs, FS)
    assert {(d.stage, d.line) for d in err.value.diagnostics} == {("vertex", 5)}

    with pytest.raises(ShaderError) as err:
        compile_program(gl, bad_vs, FS_UNDECLARED)
    stages = {(d.stage, d.line) for d in err.value.diagnostics}
    assert ("vertex", 5) in stages and ("fragment", 6) in stages   # moderngl alone stops at the vertex shader
    assert str(err.value).startswith("vertex shader and fragment shader failed to compile:")


@pytest.mark.parametrize("fs, needle", [
    (FS_LINK_MISSING, "`tangent' has no matching output"),   # input that no vertex shader output feeds
    (FS_LINK_TYPE, "`normal' declared as type `vec3', but fragment shader input declared as type `vec2'"),
])
def test_link_errors_come_back_with_stage_link(gl, fs, needle):
    with pytest.raises(ShaderError) as err:
        compile_program(gl, VS, fs)
    (d,) = err.value.diagnostics
    assert (d.stage, d.line, d.column, d.severity) == ("link", None, None, "error")
    assert needle in d.message
    assert "failed to link" in str(err.value)


def test_a_program_that_links_is_linked_once(gl, monkeypatch):
    """The stages are compiled for their logs, and moderngl links the program; the stages' own link runs only to
    explain a failure (a second link of the same program cost ~2.5 ms a grade)."""
    from grader.engine import compiler

    links: list[int] = []
    link = compiler._GL.link
    monkeypatch.setattr(compiler._GL, "link", lambda self, shaders: links.append(1) or link(self, shaders))
    program, diagnostics = compile_program(gl, VS, FS + f"// {uuid.uuid4()}\n")
    program.release()
    assert (links, diagnostics) == ([], [])
    with pytest.raises(ShaderError, match="failed to link"):
        compile_program(gl, VS, FS_LINK_MISSING)
    assert links == [1]


def test_failures_leak_no_gl_objects(gl):
    start = _marker(gl)
    for vs, fs in ((VS, FS_LINE5_SYNTAX), (VS.replace(";", "", 1), FS_UNDECLARED),
                   (VS, FS_LINK_TYPE), (VS, FS_LINK_MISSING)):
        with pytest.raises(ShaderError):
            compile_program(gl, vs, fs)
    program, _ = compile_program(gl, VS, FS)
    end = program.glo
    assert _alive(gl, start + 1, end) == []
    program.release()


def test_warnings_of_successful_compiles_are_returned(gl):
    # Mesa's shader cache skips compiling (and so warning about) source it has seen: make this one new.
    fs = FS.replace("void main() {\n", "void main() {\n    float unset;\n    color.a = unset;\n")
    fs += f"// {uuid.uuid4()}\n"
    program, diagnostics = compile_program(gl, VS, fs)
    program.release()
    (d,) = diagnostics
    assert (d.stage, d.line, d.severity, d.source_line) == ("fragment", 7, "warning", "    color.a = unset;")
    assert "uninitialized" in d.message


def test_the_same_source_warns_every_time(gl):
    # grader.engine.gl.create_context disables Mesa's shader cache, so a resubmitted shader gets its warnings again
    fs = FS.replace("void main() {\n", "void main() {\n    float unset;\n    color.a = unset;\n")
    for _ in range(2):
        program, diagnostics = compile_program(gl, VS, fs)
        program.release()
        assert [d.severity for d in diagnostics] == ["warning"]


# ----------------------------------------------------------------------------------------- injected lines

USER_FS = FS_UNDECLARED  # error on user line 6


def _user_line_of_error(gl, compiled: str, offset: int) -> Diagnostic:
    ok, log = compile_stage(gl, "fragment", compiled)
    assert not ok
    return next(d for d in parse_log(log, stage="fragment", source=USER_FS, line_offset=offset) if "nrm" in d.message)


def test_injected_defines_are_subtracted_from_driver_lines(gl):
    head, rest = USER_FS.split("\n", 1)
    injected = f"{head}\n#define LIGHTS 4\n#define SHADOWS 1\n{rest}"
    d = _user_line_of_error(gl, injected, offset=2)
    assert d.line == 6 and d.source_line == USER_FS.split("\n")[5]


def test_injected_defines_with_line_directive_need_no_offset(gl):
    head, rest = USER_FS.split("\n", 1)
    injected = f"{head}\n#define LIGHTS 4\n#define SHADOWS 1\n#line 2\n{rest}"
    d = _user_line_of_error(gl, injected, offset=0)
    assert d.line == 6 and "nrm" in d.source_line


def test_a_line_inside_the_injected_block_has_no_user_line():
    (d,) = parse_log("0:3(1): error: bad define", stage="fragment", source=USER_FS, line_offset=2)
    assert d.line is None and d.source_line is None


# ----------------------------------------------------------------------------------------- parse_log formats

def test_parse_log_other_vendors_and_fallback():
    src = "\n".join(f"line {i}" for i in range(1, 40))
    (nv,) = parse_log("0(28) : error C1008: undefined variable \"x\"", stage="vertex", source=src)
    assert (nv.line, nv.column, nv.severity, nv.source_line) == (28, None, "error", "line 28")
    assert nv.message == 'C1008: undefined variable "x"'
    amd, warn = parse_log("ERROR: 0:28: 'x' : undeclared identifier\nWARNING: 0:3: 'y' : unused\n"
                          "ERROR: 1 compilation errors.  No code generated.\n", stage="fragment", source=src)
    assert (amd.line, amd.severity, amd.message) == (28, "error", "'x' : undeclared identifier")
    assert (warn.line, warn.severity) == (3, "warning")
    (mesa_warn,) = parse_log("0:7(3): warning: `q' used uninitialized\n", stage="fragment", source=src)
    assert (mesa_warn.line, mesa_warn.column, mesa_warn.severity) == (7, 3, "warning")
    (odd,) = parse_log("the driver is having a bad day\nand says so twice", stage="link", source="")
    assert (odd.line, odd.severity, odd.message) == (None, "error", "the driver is having a bad day\nand says so twice")
    assert parse_log("", stage="vertex", source=src) == []


@pytest.mark.parametrize("line", ["nrm;", "    nrm;", "\t\tnrm;", "  x  =   nrm;", "x = /* c */ nrm;",
                                  "x =\t\t nrm ;", "x = float(1)+   nrm;"])
def test_mesa_columns_are_mapped_back_through_squeezed_blanks(gl, line):
    source = f"#version 430 core\nout vec4 c;\nvoid main() {{ float x;\n{line}\n}}\n"
    ok, log = compile_stage(gl, "fragment", source)
    d = next(d for d in parse_log(log, stage="fragment", source=source) if "nrm" in d.message)
    assert (d.line, d.column) == (4, line.index("nrm") + 1)


def test_diagnostic_to_dict():
    d = Diagnostic("fragment", 5, 3, "error", "boom", "  x")
    assert d.to_dict() == {"stage": "fragment", "line": 5, "column": 3, "severity": "error", "message": "boom",
                           "source_line": "  x"}


# ----------------------------------------------------------------------------------------- moderngl's own errors

def _moderngl_error(ctx, vs, fs) -> str:
    """Build with moderngl directly; returns its error text and frees what it leaks on compile failures."""
    start = _marker(ctx)
    with pytest.raises(moderngl.Error) as err:
        ctx.program(vertex_shader=vs, fragment_shader=fs)
    leaked = _alive(ctx, start + 1, _marker(ctx))
    if str(err.value).startswith("GLSL Compiler failed"):
        assert leaked, "moderngl no longer leaks on compile failure; compile_program could use ctx.program"
    load = ctx.mglo._context.load
    for name, kind in ((n, "Program" if ctypes.CFUNCTYPE(ctypes.c_ubyte, ctypes.c_uint)(load("glIsProgram"))(n)
                        else "Shader") for n in leaked):
        ctypes.CFUNCTYPE(None, ctypes.c_uint)(load(f"glDelete{kind}"))(name)
    return str(err.value)


def test_moderngl_error_text_formats(gl):
    bad_vs = VS.replace("normal = position;", "normal = positon;")
    vertex = _moderngl_error(gl, bad_vs, FS)
    assert vertex.startswith("GLSL Compiler failed\n\nvertex_shader\n=============\n0:5(11): error: `positon' undeclared\n\n")
    fragment = _moderngl_error(gl, VS, FS_UNDECLARED)
    assert fragment.startswith("GLSL Compiler failed\n\nfragment_shader\n===============\n0:6(")
    both = _moderngl_error(gl, bad_vs, FS_UNDECLARED)
    assert both == vertex                                            # only the first failing stage
    link = _moderngl_error(gl, VS, FS_LINK_TYPE)
    assert link.startswith("GLSL Linker failed\n\nProgram\n=======\nerror: ")

    (d,) = [d for d in parse_moderngl_error(vertex, sources={"vertex": bad_vs}) if "positon" in d.message]
    assert (d.stage, d.line, d.column, d.source_line) == ("vertex", 5, 14, "    normal = positon;")
    assert parse_moderngl_error(fragment, sources={"fragment": FS_UNDECLARED})[0].stage == "fragment"
    assert [d.stage for d in parse_moderngl_error(link, sources={})] == ["link"]


# ----------------------------------------------------------------------------------------- check_source

def test_supported_versions_are_probed_from_the_driver(gl):
    versions = supported_glsl_versions(gl)
    assert 430 in versions and 460 not in versions or "Mesa" not in gl.info["GL_VERSION"]
    if "Mesa" in gl.info["GL_VERSION"]:
        assert versions == MESA_CORE_GLSL_VERSIONS


def test_check_source_accepts_and_decodes():
    text = "// student: Jane\n/* lab 3\n */\n\n#version 430 core\nvoid main() {}\n"
    assert check_source(text.encode(), stage="fragment", filename="s.frag") == text
    assert check_source(b"\xef\xbb\xbf#version 330\n", stage="vertex", filename="s.vert") == "#version 330\n"


@pytest.mark.parametrize("source, line, words", [
    (b"#version 430 core\n" + b"//" * 40000, None, ["80018 bytes", "65536-byte limit"]),
    (b"#version 430 core\nvoid main() {\n  // caf\xe9\n}\n", 3, ["not UTF-8", "0xe9", "byte offset 40", "line 3"]),
    (b"#version 430 core\nvoid\0 main() {}\n", 2, ["NUL"]),
    (b"void main() {}\n", 1, ["must begin with a #version"]),
    (b"// only a comment\n", None, ["no #version"]),
    (b"#define X 1\n#version 430 core\n", 1, ["must begin with a #version"]),
    (b"#version 460 core\n", 1, ["GLSL version 460 is not supported", "430"]),
    (b"#version 300 es\n", 1, ["OpenGL ES", "core profile"]),
    (b"\n#version 450 compatibility\n", 2, ["'compatibility' profile"]),
    (b"#version 330 core extra\n", 1, ["malformed #version"]),
    (b"#version " + b"4" * 5000 + b" core\n", 1, ["GLSL version 444444444444... is not supported"]),
    (b"#version " + b"4" * 5000 + b" x y\n", 1, ["malformed #version directive '#version 4444", "...'"]),
])
def test_check_source_rejects(source, line, words):
    with pytest.raises(InputError) as err:
        check_source(source, stage="fragment", filename="student.frag")
    assert (err.value.file, err.value.line) == ("student.frag", line)
    for word in words:
        assert word in str(err.value)
    assert str(err.value).startswith("student.frag")


def test_check_source_uses_given_versions():
    with pytest.raises(InputError, match="supported versions: 450"):
        check_source("#version 430\n", stage="vertex", filename="v", supported_versions=[450])
