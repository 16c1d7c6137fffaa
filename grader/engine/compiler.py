"""GLSL source checks, driver-log parsing and program compilation.

Why raw GL for compiling: moderngl 5.13's ``ctx.program()`` leaks GL objects when a stage fails to
compile (it creates the program object first and returns without deleting it or the stages already
attached), stops at the first failing stage (so an error in both shaders only reports the vertex one)
and never exposes the info log of a *successful* compile (so warnings are lost). ``compile_stage`` and
``compile_program`` therefore compile and link with a dozen GL entry points loaded by
grader.engine.rawgl from the context's own loader (the same pointers moderngl uses) and always delete
what they create; ``compile_program`` then asks moderngl for the real program only once the driver has
accepted it (so a good program is compiled twice; cheap for coursework shaders, and the second time
is usually a Mesa shader-cache hit). All calls go to the current context, like moderngl's own.

moderngl's error text, for reference (``parse_moderngl_error`` reads it)::

    GLSL Compiler failed\\n\\nvertex_shader\\n=============\\n0:4(53): error: syntax error, ...\\n\\n
    GLSL Compiler failed\\n\\nfragment_shader\\n===============\\n0:4(23): error: `q' undeclared\\n...\\n\\n
    GLSL Linker failed\\n\\nProgram\\n=======\\nerror: fragment shader input `w' has no matching ...\\n\\n
"""

from __future__ import annotations

import ctypes
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import moderngl

from grader.core.errors import InputError, ShaderError
from grader.engine.rawgl import gl_functions

STAGES = ("vertex", "fragment")

#: What Mesa 22.3 (llvmpipe, GL 4.5 core) accepts, probed with ``supported_glsl_versions``. Mesa also
#: compiles 110/120/130 and 100/300/310/320 ``es`` in a core context; we reject those on purpose:
#: below 1.40 is not core-profile GLSL (other drivers refuse it) and ES is a different language.
MESA_CORE_GLSL_VERSIONS: tuple[int, ...] = (140, 150, 330, 400, 410, 420, 430, 440, 450)
_CANDIDATE_VERSIONS = (140, 150, 330, 400, 410, 420, 430, 440, 450, 460)

_GL_VERTEX_SHADER, _GL_FRAGMENT_SHADER = 0x8B31, 0x8B30
_GL_COMPILE_STATUS, _GL_LINK_STATUS, _GL_INFO_LOG_LENGTH = 0x8B81, 0x8B82, 0x8B84
_SHADER_TYPES = {"vertex": _GL_VERTEX_SHADER, "fragment": _GL_FRAGMENT_SHADER}


# --------------------------------------------------------------------------- source checks

def _line_of(text: str, index: int) -> int:
    return text.count("\n", 0, index) + 1


def _find_version(text: str) -> tuple[int, str] | None:
    """(line, rest-of-line) of the first preprocessor directive if it is ``#version``, else None.

    Comments and blank lines may come first. Raises LookupError(line) when the first directive or
    statement is something else, so the caller can say where.
    """
    # Blank out comments but keep newlines so line numbers stay right.
    no_comments = re.sub(r"//[^\n]*|/\*.*?(?:\*/|\Z)",
                         lambda m: "\n" * m.group().count("\n"), text, flags=re.S)
    for number, line in enumerate(no_comments.split("\n"), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        m = re.match(r"#\s*version\b(.*)$", stripped)
        if m:
            return number, m.group(1).strip()
        raise LookupError(number)
    return None


def check_source(source: bytes | str, *, stage: str, filename: str, max_bytes: int = 64 * 1024,
                 supported_versions=None) -> str:
    """Validate one shader file and return its text.

    Checks, in order: size (``max_bytes``), UTF-8, no NUL bytes, a ``#version`` as the first directive
    (comments and blank lines may precede it), a supported version (``supported_versions``, default
    ``MESA_CORE_GLSL_VERSIONS``; pass ``supported_glsl_versions(ctx)`` for another driver) and the core
    profile. A leading UTF-8 byte-order mark is dropped (Mesa rejects it; it shifts no line).
    Every violation is an ``InputError`` naming ``filename`` and, where it applies, the line.
    """
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, not {stage!r}")
    kind = f"{stage} shader"
    data = source.encode("utf-8", "surrogatepass") if isinstance(source, str) else bytes(source)
    if len(data) > max_bytes:
        raise InputError(f"{kind} is {len(data)} bytes, over the {max_bytes}-byte limit", file=filename)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{kind} is not UTF-8 text: invalid byte 0x{data[exc.start]:02x} at byte offset "
                         f"{exc.start} (line {line})", file=filename, line=line) from None
    text = text.removeprefix("\ufeff")
    if "\0" in text:
        raise InputError(f"{kind} contains a NUL byte", file=filename, line=_line_of(text, text.index("\0")))

    supported = tuple(sorted(supported_versions or MESA_CORE_GLSL_VERSIONS))
    wanted = f"start the file with '#version {max(supported)} core'"
    try:
        found = _find_version(text)
    except LookupError as exc:
        raise InputError(f"{kind} must begin with a #version directive (only comments and blank lines may "
                         f"come before it); {wanted}", file=filename, line=exc.args[0]) from None
    if found is None:
        raise InputError(f"{kind} has no #version directive; {wanted}", file=filename)
    line, rest = found
    m = re.fullmatch(r"(\d+)(?:\s+(\w+))?", rest)
    rest = rest if len(rest) <= 40 else rest[:37] + "..."  # as it is quoted in a message
    if not m:
        raise InputError(f"malformed #version directive '#version {rest}'; {wanted}", file=filename, line=line)
    digits, profile = m.group(1).lstrip("0") or "0", m.group(2)
    number = int(digits) if len(digits) <= 9 else None  # int() refuses over 4300 digits; no version is that long
    if profile == "es":
        raise InputError(f"OpenGL ES shaders ('#version {rest}') are not supported: the grader runs desktop "
                         f"OpenGL core profile; {wanted}", file=filename, line=line)
    if profile not in (None, "core"):
        raise InputError(f"the '{profile}' profile ('#version {rest}') is not supported: the grader runs an "
                         f"OpenGL core-profile context; use 'core'", file=filename, line=line)
    if number not in supported:
        shown_number = number if number is not None else digits[:12] + "..."
        raise InputError(f"GLSL version {shown_number} is not supported by this driver; supported versions: "
                         f"{', '.join(map(str, supported))}", file=filename, line=line)
    return text


# --------------------------------------------------------------------------- diagnostics

@dataclass(frozen=True)
class Diagnostic:
    """One compiler or linker message, positioned in the user's original file."""

    stage: str                # "vertex" | "fragment" | "link"
    line: int | None          # 1-based line in the original file; None if unknown or in injected code
    column: int | None        # 1-based column in source_line when the driver gives one (Mesa does)
    severity: str             # "error" | "warning"
    message: str
    source_line: str | None   # text of the offending line

    def to_dict(self) -> dict:
        return asdict(self)

    def __str__(self) -> str:
        where = "" if self.line is None else f"line {self.line}" + (f":{self.column}" if self.column else "")
        return f"{self.stage}: {where + ': ' if where else ''}{self.severity}: {self.message}"


_LOG_PATTERNS = (
    # Mesa:        0:28(16): error: ...   0:2(1): preprocessor error: ...
    re.compile(r"\d+:(?P<line>\d+)\((?P<col>\d+)\):\s*(?:preprocessor\s+)?(?P<sev>error|warning)\s*:\s*(?P<msg>.*)", re.I),
    # NVIDIA:      0(28) : error C1008: ...
    re.compile(r"\d+\((?P<line>\d+)\)\s*:\s*(?P<sev>error|warning)\s*(?P<msg>.*)", re.I),
    # AMD/glslang: ERROR: 0:28: '...' : ...
    re.compile(r"(?P<sev>error|warning)\s*:\s*\d+:(?P<line>\d+):\s*(?P<msg>.*)", re.I),
    # No position: error: ... (Mesa link log), WARNING: ...
    re.compile(r"(?P<sev>error|warning)\s*:\s*(?P<msg>.*)", re.I),
)
_LOG_NOISE = re.compile(r"(?:ERROR:\s*)?\d+ compilation errors?\.\s+No code generated\.?", re.I)  # glslang summary


def _skip_blank(text: str, i: int) -> int:
    """End of the run of blanks and comments starting at ``text[i]`` (``i`` itself if there is none)."""
    while i < len(text):
        if text[i] in " \t\f\v\r":
            i += 1
        elif text.startswith("/*", i):
            end = text.find("*/", i + 2)
            i = len(text) if end < 0 else end + 2
        elif text.startswith("//", i):
            i = len(text)
        else:
            break
    return i


def _mesa_column(text: str, column: int) -> int:
    """Map a Mesa column back to the source line.

    Mesa counts columns in its preprocessor's output, where every run of blanks and comments became one
    space ("    x =   y" is reported as " x = y"). Lines starting inside a block comment or using
    macros can still be off; then the driver's column is returned as is.
    """
    counted, i = 0, 0
    while i < len(text):
        end = _skip_blank(text, i)
        counted += 1
        if counted == column:
            return i + 1
        i = max(end, i + 1)
    return column


def _source_lines(source: str) -> list[str]:
    return [line.removesuffix("\r") for line in source.split("\n")]


def _version_line(source: str) -> int:
    try:
        found = _find_version(source)
    except LookupError:
        return 0
    return found[0] if found else 0


def parse_log(log: str, *, stage: str, source: str, line_offset: int = 0) -> list[Diagnostic]:
    """Parse a driver info log (Mesa, NVIDIA, AMD/glslang forms) into diagnostics.

    ``source`` is the user's original text (for ``source_line``). ``line_offset`` is the number of lines
    injected right after the ``#version`` line without a ``#line`` fix-up: lines past them move back by
    that much, lines inside them get ``line=None``. (If the injection ends with ``#line``, pass 0.)
    A text line that matches no pattern continues the previous message, or, if nothing came before,
    starts a position-less error, so no text is ever dropped.
    """
    lines = _source_lines(source)
    version_line = _version_line(source) if line_offset else 0
    out: list[dict] = []
    for raw in log.splitlines():
        text = raw.strip()
        if not text or _LOG_NOISE.fullmatch(text):
            continue
        for pattern in _LOG_PATTERNS:
            m = pattern.fullmatch(text)
            if m:
                break
        if m is None:
            if out:
                out[-1]["message"] += "\n" + text
            else:
                out.append(dict(stage=stage, line=None, column=None, severity="error", message=text,
                                source_line=None))
            continue
        groups = m.groupdict()
        line = int(groups["line"]) if groups.get("line") else None
        if line is not None and line_offset and line > version_line:
            line = line - line_offset if line > version_line + line_offset else None
        source_line = lines[line - 1] if line is not None and 0 < line <= len(lines) else None
        column = int(groups["col"]) if groups.get("col") else None
        if column is not None and source_line is not None:
            column = _mesa_column(source_line, column)
        message = groups["msg"].strip()
        if line is not None and column is not None and "syntax error" in message:
            message += _missing_semicolon_hint(lines, line, column)
        out.append(dict(stage=stage, line=line, column=column, severity=groups["sev"].lower(),
                        message=message, source_line=source_line))
    return [Diagnostic(**d) for d in out]


def _code_part(line: str) -> str:
    """A line without its // comment and trailing blanks (block comments are not followed: a hint, not a parse)."""
    return line.split("//", 1)[0].rstrip()


def _missing_semicolon_hint(lines: list[str], line: int, column: int) -> str:
    """A note for a syntax error at the first token of a line whose previous statement line ends without ';', '{',
    '}' or ',': the compiler only notices a missing ';' at the next token, a line or more later."""
    if not 0 < line <= len(lines):
        return ""
    text = lines[line - 1]
    if column != len(text) - len(text.lstrip()) + 1:
        return ""
    before = line - 1
    while before >= 1 and (not _code_part(lines[before - 1]) or _code_part(lines[before - 1]).lstrip()
                           .startswith(("/*", "*"))):
        before -= 1
    if before < 1:
        return ""
    code = _code_part(lines[before - 1])
    if code.endswith((";", "{", "}", ",", "(")) or code.lstrip().startswith("#"):
        return ""
    return f" (the error is at the start of line {line}: the statement before it, line {before}, may be missing a ';')"


_MODERNGL_TITLES = {"vertex_shader": "vertex", "fragment_shader": "fragment", "Program": "link"}


def parse_moderngl_error(text: str, *, sources: dict[str, str]) -> list[Diagnostic]:
    """Diagnostics from the text of a ``moderngl.Error`` raised by ``ctx.program``.

    The text is a header ("GLSL Compiler failed" / "GLSL Linker failed"), a title line (vertex_shader,
    fragment_shader, Program) underlined with '=', then the driver log. Note moderngl strips leading
    whitespace from each source before compiling, so lines are off if the file starts with blank lines.
    """
    m = re.match(r"\s*GLSL (?:Compiler|Linker) failed\s*\n\s*(\w+)\s*\n=+\n(.*)", text, re.S)
    if not m or m.group(1) not in _MODERNGL_TITLES:
        return parse_log(text, stage="link", source="")
    stage = _MODERNGL_TITLES[m.group(1)]
    return parse_log(m.group(2), stage=stage, source=sources.get(stage, ""))


# --------------------------------------------------------------------------- raw GL compile / link

class _GL:
    """The few GL entry points needed to compile and link, from the context's own loader."""

    _NAMES = ("glCreateShader", "glShaderSource", "glCompileShader", "glGetShaderiv", "glGetShaderInfoLog",
              "glDeleteShader", "glCreateProgram", "glAttachShader", "glLinkProgram", "glGetProgramiv",
              "glGetProgramInfoLog", "glDeleteProgram", "glGetError")

    # ctypes functions with the C signatures of grader.engine.rawgl.SIGNATURES (pointer arguments: ctypes objects)
    CreateShader: Callable[[int], int]
    ShaderSource: Callable[[int, int, Any, Any], None]
    CompileShader: Callable[[int], None]
    GetShaderiv: Callable[[int, int, Any], None]
    GetShaderInfoLog: Callable[[int, int, Any, Any], None]
    DeleteShader: Callable[[int], None]
    CreateProgram: Callable[[], int]
    AttachShader: Callable[[int, int], None]
    LinkProgram: Callable[[int], None]
    GetProgramiv: Callable[[int, int, Any], None]
    GetProgramInfoLog: Callable[[int, int, Any, Any], None]
    DeleteProgram: Callable[[int], None]
    GetError: Callable[[], int]

    def __init__(self, ctx: moderngl.Context) -> None:
        (self.CreateShader, self.ShaderSource, self.CompileShader, self.GetShaderiv, self.GetShaderInfoLog,
         self.DeleteShader, self.CreateProgram, self.AttachShader, self.LinkProgram, self.GetProgramiv,
         self.GetProgramInfoLog, self.DeleteProgram, self.GetError) = gl_functions(ctx, *self._NAMES)

    def _log(self, get_iv: Callable[[int, int, Any], None], get_log: Callable[[int, int, Any, Any], None],
             obj: int) -> str:
        length = ctypes.c_int(0)
        get_iv(obj, _GL_INFO_LOG_LENGTH, ctypes.byref(length))
        if length.value <= 1:
            return ""
        buf = ctypes.create_string_buffer(length.value)
        get_log(obj, length.value, None, buf)
        return buf.value.decode("utf-8", "replace")

    def compile(self, stage: str, source: str) -> tuple[int, bool, str]:
        """(shader object, compiled?, info log). The caller deletes the object."""
        shader = self.CreateShader(_SHADER_TYPES[stage])
        data = source.encode("utf-8")
        self.ShaderSource(shader, 1, (ctypes.c_char_p * 1)(data), (ctypes.c_int * 1)(len(data)))
        self.CompileShader(shader)
        status = ctypes.c_int(0)
        self.GetShaderiv(shader, _GL_COMPILE_STATUS, ctypes.byref(status))
        return shader, bool(status.value), self._log(self.GetShaderiv, self.GetShaderInfoLog, shader)

    def link(self, shaders: list[int]) -> tuple[bool, str]:
        program = self.CreateProgram()
        try:
            for shader in shaders:
                self.AttachShader(program, shader)
            self.LinkProgram(program)
            status = ctypes.c_int(0)
            self.GetProgramiv(program, _GL_LINK_STATUS, ctypes.byref(status))
            return bool(status.value), self._log(self.GetProgramiv, self.GetProgramInfoLog, program)
        finally:
            self.DeleteProgram(program)  # also detaches the shaders

    def program_log(self, program: int) -> str:
        """The info log of a linked program object (what its link wrote)."""
        return self._log(self.GetProgramiv, self.GetProgramInfoLog, program)

    def drain_errors(self) -> None:
        for _ in range(32):
            if self.GetError() == 0:
                return


def compile_stage(ctx: moderngl.Context, stage: str, source: str) -> tuple[bool, str]:
    """Compile one stage on ``ctx`` and return (compiled?, raw driver info log); keeps nothing."""
    gl = _GL(ctx)
    shader, ok, log = gl.compile(stage, source)
    gl.DeleteShader(shader)
    gl.drain_errors()
    return ok, log


_supported_cache: dict[tuple[str, ...], tuple[int, ...]] = {}


def supported_glsl_versions(ctx: moderngl.Context) -> tuple[int, ...]:
    """Core-profile GLSL versions (140 and up) this context's driver compiles, probed once per driver."""
    key = tuple(str(ctx.info.get(k, "")) for k in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION"))
    if key not in _supported_cache:
        _supported_cache[key] = tuple(
            v for v in _CANDIDATE_VERSIONS
            if compile_stage(ctx, "vertex", f"#version {v}\nvoid main() {{ gl_Position = vec4(0.0); }}\n")[0]
        )
    return _supported_cache[key]


def _summary(title: str, diagnostics: list[Diagnostic], names: dict[str, str]) -> str:
    shown = [d for d in diagnostics if d.severity == "error"] or diagnostics
    lines = [title]
    for d in shown:
        where = names.get(d.stage, "link") + ("" if d.line is None else f":{d.line}")
        where += f":{d.column}" if d.line is not None and d.column else ""
        lines.append(f"  {where}: {d.severity}: {d.message}")
    return "\n".join(lines)


def compile_program(ctx: moderngl.Context, vertex_source: str, fragment_source: str, *,
                    vertex_name: str = "vertex shader",
                    fragment_name: str = "fragment shader") -> tuple[moderngl.Program, list[Diagnostic]]:
    """Compile and link a vertex + fragment program; return it with the driver's warnings.

    Both stages are always compiled, so errors in both files are reported together; moderngl then builds the
    program (one link: the link's warnings are its info log), and only when that fails are the stages linked
    again for the driver's own account of the failure. Compile errors carry
    stage "vertex"/"fragment" and the line in the given source; link errors carry stage "link" (no line).
    On failure raises ``ShaderError(message, diagnostics)``; nothing is left allocated on the context and
    GL's error flag is clear afterwards (pending GL errors are drained, including ones from before).
    Warnings come from the driver's own info logs (Mesa writes them, e.g. "used uninitialized"). They
    are best effort: Mesa's shader cache skips compiling a source it has compiled before, and then there
    is no log and no warning. Run with MESA_SHADER_CACHE_DISABLE=true (set before the context is made)
    where warnings must be reproducible.
    """
    names = {"vertex": vertex_name, "fragment": fragment_name}
    sources = {"vertex": vertex_source, "fragment": fragment_source}
    gl = _GL(ctx)
    diagnostics: list[Diagnostic] = []
    shaders: list[int] = []
    try:
        failed = []
        for stage in STAGES:
            shader, ok, log = gl.compile(stage, sources[stage])
            shaders.append(shader)
            diagnostics += parse_log(log, stage=stage, source=sources[stage])
            if not ok:
                failed.append(names[stage])
                if not any(d.stage == stage and d.severity == "error" for d in diagnostics):
                    diagnostics.append(Diagnostic(stage, None, None, "error", "compilation failed (empty log)", None))
        if failed:
            raise ShaderError(_summary(f"{' and '.join(failed)} failed to compile:", diagnostics, names),
                              diagnostics)
        # moderngl links the program (from its own copies of the stages): its info log is the link's log. Only
        # when that fails is the program linked from the stages above, for the driver's own log of the failure.
        try:
            program: moderngl.Program | None = ctx.program(vertex_shader=vertex_source,
                                                           fragment_shader=fragment_source)
            failure = None
        except moderngl.Error as exc:
            program, failure = None, exc
        gl.drain_errors()
        if program is not None:
            diagnostics += parse_log(gl.program_log(program.glo), stage="link", source="")
            return program, diagnostics
        linked, log = gl.link(shaders)
        link_diagnostics = parse_log(log, stage="link", source="")
        diagnostics += link_diagnostics
        if not linked:
            if not any(d.severity == "error" for d in link_diagnostics):
                diagnostics.append(Diagnostic("link", None, None, "error", "linking failed (empty log)", None))
            raise ShaderError(_summary(f"{vertex_name} and {fragment_name} failed to link:", diagnostics, names),
                              diagnostics)
        # the driver links the stages, but moderngl did not build the program: should not happen
        found = parse_moderngl_error(str(failure), sources=sources)
        raise ShaderError(_summary("moderngl failed to build the program:", found, names), found) from failure
    finally:
        for shader in shaders:
            gl.DeleteShader(shader)
        gl.drain_errors()
