"""Autograder kits: what an instructor uploads to Gradescope or PrairieLearn to grade one assignment there.

Both kits run the same thing, `grader grade SUBMISSION --gradescope FILE` or `--prairielearn FILE` (the mappings of
grader.classroom.exports), with the assignment and profile written into a `kit.env` file beside the entry point;
an assignment or profile given as a file is copied into the kit (`assignment/`, `profile/`, with the scene files
it names by relative path), a built-in one stays a name. The grader itself travels as a wheel of this package.

Gradescope (https://gradescope-autograders.readthedocs.io/en/latest/specs/): a zip with `setup.sh` (installs the
wheel and Mesa's EGL driver on Gradescope's Ubuntu image, warms the render cache) and `run_autograder` (grades
`$AUTOGRADER_ROOT/submission`, default `/autograder`, into `results/results.json`).

PrairieLearn (https://prairielearn.readthedocs.io/en/latest/externalGrading/): a folder with `image/` (a
Dockerfile and the entry point `grade-shaders`, which grades `$GRADE_ROOT/student`, default `/grade`, into
`results/results.json`) and `questions/NAME/` (an example question: `info.json` with `externalGradingOptions`,
`question.html` with an editor per shader, and `tests/`, the question's kit.env and files).

The entry points are bash scripts in `templates/` (package data); docs/kits.md shows the two commands per platform.
"""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path, PurePosixPath

import jinja2

from grader import __version__
from grader.core.errors import InputError
from grader.interface.files import builtin_profile_paths, load_profile
from grader.spec.assignments import Assignment, builtin_assignments, resolve_assignment
from grader.spec.scene import builtin_scene_paths

#: Seconds one submission may take on Gradescope (its own default limit for a whole run is 10 minutes).
GRADESCOPE_TIMEOUT_S = 60.0
#: Seconds one submission may take on PrairieLearn: well inside the 30 s PrairieLearn gives a grading job by
#: default (the container's start and Python's imports come on top; docs/kits.md has the measured times).
PRAIRIELEARN_TIMEOUT_S = 20.0
#: What externalGradingOptions.timeout is set to (PrairieLearn's default).
PRAIRIELEARN_JOB_TIMEOUT_S = 30
#: The image name an example question refers to (the instructor tags and pushes the image under it).
DEFAULT_IMAGE = "shader-grader-prairielearn"


class KitError(InputError):
    """A kit cannot be made from these inputs (an assignment's files outside its folder, no wheel to ship)."""


@dataclass(frozen=True)
class KitFiles:
    """What a kit needs to know what to grade: kit.env and the files it names (path in the kit -> bytes)."""

    assignment: Assignment
    profile: str
    env: str
    files: dict[str, bytes]


def _template(name: str) -> bytes:
    return (files("grader.classroom.kits") / "templates" / name).read_bytes()


def _relative_inside(path: str, what: str, owner: Path) -> PurePosixPath:
    rel = PurePosixPath(Path(path).as_posix())
    if rel.is_absolute() or ".." in rel.parts:
        raise KitError(f"{what} '{path}' is outside the assignment's folder: put it beside the assignment "
                       "file (or below it) so the kit can carry it", file=str(owner))
    return rel


def kit_files(assignment_ref: str | Path, profile_ref: str | Path = "pv227", *, timeout_s: float) -> KitFiles:
    """The assignment and profile as the kit carries them, validated here (a broken file fails now, not on the
    platform)."""
    assignment = resolve_assignment(assignment_ref)
    profile = load_profile(profile_ref)
    out: dict[str, bytes] = {}
    if str(assignment_ref) in builtin_assignments():
        assignment_arg = str(assignment_ref)
    else:
        source = Path(assignment_ref)
        assignment_arg = f"assignment/{source.name}"
        out[assignment_arg] = source.read_bytes()
        scenes = builtin_scene_paths()
        for entry in assignment.scenes:
            if entry.scene in scenes:
                continue
            rel = _relative_inside(entry.scene, "scene", source)
            out[f"assignment/{rel}"] = (assignment.base_dir / Path(rel)).read_bytes()
    if _is_builtin_profile(str(profile_ref)):
        profile_arg = str(profile_ref)
    else:
        profile_arg = f"profile/{Path(profile_ref).name}"
        out[profile_arg] = Path(profile_ref).read_bytes()
    env = "\n".join([
        f"# made by grader {__version__} `grader kit` (docs/kits.md); read by the kit's entry point, relative "
        "paths from this folder",
        f"ASSIGNMENT={shlex.quote(assignment_arg)}",
        f"PROFILE={shlex.quote(profile_arg)}",
        f"TIMEOUT={shlex.quote(f'{timeout_s:g}')}",
        ""])
    return KitFiles(assignment, profile.name, env, out)


def _is_builtin_profile(ref: str) -> bool:
    return ref in builtin_profile_paths()


def source_checkout() -> Path | None:
    """The source checkout this package runs from (an editable install), or None (an installed wheel)."""
    root = Path(__file__).resolve().parents[3]
    return root if (root / "pyproject.toml").is_file() and (root / "grader" / "__init__.py").is_file() else None


def build_wheel(dest: Path) -> Path:
    """A wheel of this package built from its source checkout into `dest` (pip wheel, no dependencies)."""
    root = source_checkout()
    if root is None:
        raise KitError("this grader is installed from a wheel, not a source checkout: pass the wheel to ship "
                       "with --wheel FILE (shader_grader-*.whl)")
    with tempfile.TemporaryDirectory(prefix="grader-kit-src-") as tmp:
        # a clean copy: setuptools' build/ folder in the checkout keeps stale files
        src = Path(tmp) / "src"
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "dist")
        src.mkdir()
        for name in ("pyproject.toml", "README.md", "grader"):
            path = root / name
            if path.is_dir():
                shutil.copytree(path, src / name, ignore=ignore)
            elif path.exists():
                shutil.copy2(path, src / name)
        done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dest), str(src)],
                              capture_output=True, text=True)
    wheels = sorted(dest.glob(f"shader_grader-{__version__}-*.whl"))
    if done.returncode != 0 or not wheels:
        raise KitError(f"could not build the grader's wheel (pip wheel): {done.stderr.strip()[-2000:]}; pass one "
                       "with --wheel FILE")
    return wheels[-1]


def _wheel(wheel: Path | None, scratch: Path) -> Path:
    if wheel is None:
        return build_wheel(scratch)
    if not wheel.is_file() or not wheel.name.endswith(".whl"):
        raise KitError("not a wheel file (shader_grader-*.whl)", file=str(wheel))
    return wheel


def gradescope_kit(assignment_ref: str | Path, out: Path, *, profile_ref: str | Path = "pv227",
                   wheel: Path | None = None, timeout_s: float = GRADESCOPE_TIMEOUT_S) -> Path:
    """Write Gradescope's autograder zip to `out`; returns `out`."""
    kit = kit_files(assignment_ref, profile_ref, timeout_s=timeout_s)
    with tempfile.TemporaryDirectory(prefix="grader-kit-") as tmp:
        whl = _wheel(wheel, Path(tmp))
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
            _add(z, "setup.sh", _template("gradescope/setup.sh"), executable=True)
            _add(z, "run_autograder", _template("gradescope/run_autograder"), executable=True)
            _add(z, "common.sh", _template("common.sh"))
            _add(z, "kit.env", kit.env.encode())
            for name, data in kit.files.items():
                _add(z, name, data)
            _add(z, whl.name, whl.read_bytes())
    return out


def _add(z: zipfile.ZipFile, name: str, data: bytes, *, executable: bool = False) -> None:
    info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (0o100755 if executable else 0o100644) << 16
    z.writestr(info, data)


def prairielearn_kit(assignment_ref: str | Path, out: Path, *, profile_ref: str | Path = "pv227",
                     wheel: Path | None = None, image: str = DEFAULT_IMAGE,
                     timeout_s: float = PRAIRIELEARN_TIMEOUT_S) -> Path:
    """Write PrairieLearn's image recipe (`out/image/`) and an example question (`out/questions/NAME/`) into the
    folder `out`; returns the question's folder."""
    kit = kit_files(assignment_ref, profile_ref, timeout_s=timeout_s)
    a = kit.assignment
    env = jinja2.Environment(autoescape=True, keep_trailing_newline=True, undefined=jinja2.StrictUndefined)
    image_dir, question = out / "image", out / "questions" / a.name
    with tempfile.TemporaryDirectory(prefix="grader-kit-") as tmp:
        whl = _wheel(wheel, Path(tmp))
        image_dir.mkdir(parents=True, exist_ok=True)
        for old in image_dir.glob("shader_grader-*.whl"):
            old.unlink()
        shutil.copy2(whl, image_dir / whl.name)
    plain = jinja2.Environment(autoescape=False, keep_trailing_newline=True, undefined=jinja2.StrictUndefined)
    (image_dir / "Dockerfile").write_text(
        plain.from_string(_template("prairielearn/Dockerfile").decode()).render(image=image, wheel=whl.name))
    (image_dir / "common.sh").write_bytes(_template("common.sh"))
    entry = image_dir / "grade-shaders"
    entry.write_bytes(_template("prairielearn/grade-shaders"))
    entry.chmod(0o755)
    tests = question / "tests"
    for folder in (image_dir / "kit", tests):
        shutil.rmtree(folder, ignore_errors=True)
        _write_kit(folder, kit)
    info_path = question / "info.json"
    old_uuid = json.loads(info_path.read_text()).get("uuid") if info_path.is_file() else None
    info = {
        "uuid": old_uuid or str(uuid.uuid4()),
        "title": a.title,
        "topic": "Shaders",
        "tags": ["shader-grader", a.name],
        "type": "v3",
        "singleVariant": True,
        "gradingMethod": "External",
        "externalGradingOptions": {"enabled": True, "image": image, "entrypoint": "/usr/local/bin/grade-shaders",
                                   "timeout": PRAIRIELEARN_JOB_TIMEOUT_S},
    }
    info_path.write_text(json.dumps(info, indent=2) + "\n")
    (question / "question.html").write_text(env.from_string(_template("prairielearn/question.html").decode()).render(
        title=a.title, description=a.description.strip(), model=a.model, profile=kit.profile))
    return question


def _write_kit(folder: Path, kit: KitFiles) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "kit.env").write_text(kit.env)
    for name, data in kit.files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
