"""The instructor's course folder (GRADER_COURSE_DIR, `grader serve --course`): its assignments and profiles are
offered besides the built-in ones and graded like them; a bad file stops the server at start with exit code 2
and a message naming the file and the field."""

from __future__ import annotations

import os
import shutil
import subprocess

from grader.core.resources import data_dir

from ._server import GRADER, REPO, Server, free_port, new_student, submit, wait_done


def _course(root):
    """A course folder: an assignment over a built-in scene and a scene file of its own, and a profile."""
    (root / "assignments").mkdir(parents=True)
    (root / "profiles").mkdir()
    (root / "scenes").mkdir()
    shutil.copy(data_dir("scenes") / "diffuse-pawns.toml", root / "scenes" / "our-pawns.toml")
    (root / "assignments" / "lambert-week-3.toml").write_text(
        'title = "Week 3: Lambert"\ndescription = "Our own diffuse assignment."\nmodel = "gouraud"\n'
        '[[scenes]]\nscene = "diffuse-spheres"\nvisibility = "visible"\nweight = 1.0\n'
        '[[scenes]]\nscene = "../scenes/our-pawns.toml"\nvisibility = "hidden"\nweight = 1.0\n')
    text = (data_dir("profiles") / "uniforms.toml").read_text().replace('name = "uniforms"', 'name = "our-framework"')
    (root / "profiles" / "our-framework.toml").write_text(text)
    return root


def test_a_course_folder_adds_assignments_and_profiles_that_grade_like_built_in_ones(tmp_path):
    course = _course(tmp_path / "course")
    with Server(tmp_path / "data", GRADER_WORKERS="1", GRADER_COURSE_DIR=str(course)) as server:
        assert "course assignment 'lambert-week-3' from" in server.output(tail=None)
        anyone = server.client()
        assignments = {a["name"]: a for a in anyone.get("/api/assignments").json()}
        assert assignments["lambert-week-3"]["source"] == "course" and assignments["diffuse"]["source"] == "built-in"
        ours = assignments["lambert-week-3"]
        assert (ours["visible_scenes"], ours["hidden_scenes"]) == (1, 1)
        profiles = {p["name"]: p["source"] for p in anyone.get("/api/profiles").json()}
        assert profiles["our-framework"] == "course" and profiles["pv227"] == "built-in"
        student = server.client(new_student(server, "course-student"))
        detail = wait_done(student, submit(student, "lambert-week-3", "correct-uniforms", source_assignment="diffuse",
                                           profile="our-framework"))
        assert (detail["status"], detail["score"]) == ("graded", 100.0), detail
        assert detail["result"]["hidden"]["passed"] is True  # its own scene file, hidden, graded too
        book = server.instructor.get("/api/gradebook").json()
        assert "lambert-week-3" in book["assignments"]


def _serve(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")}
    return subprocess.run([str(GRADER), "serve", "--port", str(free_port()), *args], env=base | env,
                          capture_output=True, text=True, timeout=120, cwd=REPO)


def test_a_bad_course_file_stops_the_server_naming_the_file_and_the_field(tmp_path):
    course = _course(tmp_path / "course")
    env = {"GRADER_DATA_DIR": str(tmp_path / "data")}
    bad_assignment = course / "assignments" / "lambert-week-3.toml"
    bad_assignment.write_text(bad_assignment.read_text().replace('model = "gouraud"', 'model = "gourad"'))
    done = _serve(env, "--course", str(course))
    assert done.returncode == 2, done.stderr
    assert f"{bad_assignment}: model:" in done.stderr and "Traceback" not in done.stderr, done.stderr

    course = _course(tmp_path / "course2")
    profile = course / "profiles" / "our-framework.toml"
    profile.write_text(profile.read_text().replace('type = ["vec3", "vec4"]', 'type = ["vec2"]'))
    done = _serve(env | {"GRADER_COURSE_DIR": str(course)})
    assert done.returncode == 2 and f"{profile}: attributes.position.type:" in done.stderr, done.stderr

    course = _course(tmp_path / "course3")
    (course / "scenes" / "our-pawns.toml").unlink()
    done = _serve(env, "--course", str(course))
    where = f"{course / 'assignments' / 'lambert-week-3.toml'}: scenes[1].scene: unknown scene '../scenes/our-pawns"
    assert done.returncode == 2 and where in done.stderr, done.stderr

    done = _serve(env, "--course", str(tmp_path))  # no assignments/ nor profiles/ in it
    assert done.returncode == 2 and "not a course folder" in done.stderr and "GRADER_COURSE_DIR" in done.stderr
