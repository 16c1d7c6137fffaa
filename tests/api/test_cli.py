"""`grader students ...` against the database a running server uses, and `grader serve` refusing bad settings."""

from __future__ import annotations

import csv
import io
import os
import subprocess

from ._server import GRADER, REPO


def _grader(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")}
    return subprocess.run([str(GRADER), *args], env=base | env, capture_output=True, text=True, timeout=120,
                          cwd=REPO)


def test_students_add_token_and_list_work_with_the_running_server(server, unique):
    name = unique("cli")
    added = _grader("students", "add", name, env=server.env)
    assert added.returncode == 0, added.stderr
    token = added.stdout.strip().splitlines()[-1]
    assert f"'{name}'" in added.stdout
    assert server.client(token).get("/api/me").json()["name"] == name  # the server sees the CLI's student

    again = _grader("students", "add", name, env=server.env)
    assert again.returncode == 2 and "exists already" in again.stderr

    replaced = _grader("students", "token", name, env=server.env)
    assert replaced.returncode == 0
    new_token = replaced.stdout.strip().splitlines()[-1]
    assert server.client(token).get("/api/me").status_code == 401
    assert server.client(new_token).get("/api/me").status_code == 200

    listed = _grader("students", "list", env=server.env)
    assert listed.returncode == 0 and name in listed.stdout
    assert _grader("students", "token", "nobody-by-this-name", env=server.env).returncode == 2
    assert _grader("students", "add", "bad\tname", env=server.env).returncode == 2


def test_serve_refuses_bad_settings_naming_the_variable(tmp_path):
    done = _grader("serve", env={"GRADER_DATA_DIR": str(tmp_path), "GRADER_WORKERS": "many"})
    assert done.returncode == 2 and "GRADER_WORKERS" in done.stderr
    done = _grader("serve", env={"GRADER_DATA_DIR": str(tmp_path), "GRADER_TIMEOUT_S": "-1"})
    assert done.returncode == 2 and "GRADER_TIMEOUT_S" in done.stderr


def test_serve_refuses_an_unusable_database_or_data_folder_with_exit_2(tmp_path):
    """A clear message naming the variable and exit code 2, not a traceback from the server's start-up (3)."""
    from ._server import free_port

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    data = str(tmp_path / "data")
    cases = [({"GRADER_DATA_DIR": str(blocker / "data")}, "GRADER_DATA_DIR", "cannot use the data folder"),
             ({"GRADER_DATA_DIR": data, "GRADER_DATABASE_URL": "not a url"}, "GRADER_DATABASE_URL",
              "not a usable database URL"),
             ({"GRADER_DATA_DIR": data, "GRADER_DATABASE_URL": "nosuchdb://x/y"}, "GRADER_DATABASE_URL",
              "not a usable database URL"),
             ({"GRADER_DATA_DIR": data, "GRADER_DATABASE_URL": f"sqlite:///{blocker}/grader.db"},
              "GRADER_DATABASE_URL", "database URL"),
             ({"GRADER_DATA_DIR": data,
               "GRADER_DATABASE_URL": f"postgresql+psycopg://u:hunter2@127.0.0.1:{free_port()}/db"},
              "GRADER_DATABASE_URL", "cannot open the database postgresql+psycopg://u:***@127.0.0.1")]
    for env, variable, words in cases:
        done = _grader("serve", "--port", str(free_port()), env=env)
        assert done.returncode == 2, (env, done.stdout, done.stderr)
        assert variable in done.stderr and words in done.stderr, (env, done.stderr)
        assert "Traceback" not in done.stderr + done.stdout and "hunter2" not in done.stderr


def test_students_from_another_folder_find_the_servers_database_or_refuse_to_make_a_new_one(server, unique, tmp_path):
    """Issue 14: run from elsewhere, `students add` used to make an empty ./data there and print a token the
    server did not know. Now it says where it looked and refuses, unless told the data folder or --create."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    base = {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")}

    def grader(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(GRADER), "students", *args], env=base, capture_output=True, text=True,
                              timeout=120, cwd=elsewhere)

    name = unique("cli-data")
    refused = grader("add", name)
    assert refused.returncode == 2, refused.stdout
    assert f"looked for {elsewhere / 'data' / 'grader.db'}" in refused.stderr and "--create" in refused.stderr
    assert "./data of the working folder" in refused.stderr
    assert not (elsewhere / "data").exists()  # nothing made
    assert grader("list").returncode == 2

    added = grader("add", name, "--data", str(server.data_dir))
    assert added.returncode == 0, added.stderr
    assert f"database: sqlite:///{server.data_dir / 'grader.db'}" in added.stderr
    token = added.stdout.strip().splitlines()[-1]
    assert server.client(token).get("/api/me").json()["name"] == name

    made = grader("add", "first-of-a-new-class", "--create")
    assert made.returncode == 0 and (elsewhere / "data" / "grader.db").is_file(), made.stderr
    assert f"database: sqlite:///{elsewhere / 'data' / 'grader.db'}" in made.stderr


def test_students_import_adds_a_roster_to_the_servers_database_and_writes_the_tokens_once(server, unique, tmp_path):
    prefix = unique("cli-roster")
    roster = tmp_path / "class.csv"
    roster.write_text(f"name,id\n{prefix} Ada,{prefix}-1\n,{prefix}-2\n{prefix} Bo,{prefix}-3\n")
    tokens = tmp_path / "tokens.csv"
    done = _grader("students", "import", str(roster), "--tokens", str(tokens), "--data", str(server.data_dir), env={})
    assert done.returncode == 0, done.stderr
    assert f"{roster}:3: name: the name is empty" in done.stderr and "2 added, 0 skipped" in done.stderr
    assert oct(tokens.stat().st_mode & 0o777) == "0o600"
    rows = list(csv.DictReader(io.StringIO(tokens.read_text())))
    assert [r["name"] for r in rows] == [f"{prefix} Ada", f"{prefix} Bo"]
    assert server.client(rows[0]["token"]).get("/api/me").json()["name"] == f"{prefix} Ada"
    again = _grader("students", "import", str(roster), "--tokens", str(tokens), "--data", str(server.data_dir), env={})
    assert again.returncode == 2 and "choose a new file" in again.stderr  # the earlier tokens are kept
    assert tokens.read_text().count("\n") == 3
    printed = _grader("students", "import", str(roster), "--data", str(server.data_dir), env={})
    assert printed.returncode == 0 and "0 added, 2 skipped" in printed.stderr
    assert printed.stdout.strip() == "student_id,external_id,name,email,token"
