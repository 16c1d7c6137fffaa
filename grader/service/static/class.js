// shader-grader web page, the instructor's class: add students (one, or a CSV roster), hand out their tokens
// (shown once; a roster's as a CSV download), revoke or reissue tokens, deactivate students, and the gradebook
// (best or latest score per assignment, as a table and a CSV download). Uses app.js's helpers (window.graderPage).
// Everything shown from the server goes through textContent (never innerHTML).
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const page = () => window.graderPage;
  const state = { students: [], choice: "best", active: false };

  /** Saves `blob` as a file named `name` (a blob: URL through a temporary link). */
  function download(blob, name) {
    const url = URL.createObjectURL(blob);
    const link = document.createElement("a");
    link.href = url;
    link.download = name;
    document.body.append(link);
    link.click();
    link.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10_000);
  }

  function today() {
    return new Date().toISOString().slice(0, 10);
  }

  // --- tokens: shown once --------------------------------------------------------------------------------

  /** Shows new tokens (once: they are not kept anywhere, by the server or this page). */
  function showTokens(entries, csvText) {
    const { h } = page();
    const box = $("token-box");
    const rows = entries.map((e) => h("tr", {},
      h("th", { scope: "row" }, e.name), h("td", {}, e.external_id || "–"),
      h("td", {}, h("code", { class: "token-value" }, e.token))));
    box.replaceChildren(
      h("h3", {}, entries.length === 1 ? `Token of ${entries[0].name}` : `Tokens of the ${entries.length} students added`),
      h("p", { class: "hint" }, "Shown only now: the server keeps only a hash. Copy or download them and hand each " +
        "student theirs. A lost token cannot be shown again: issue a new one below."),
      h("table", { class: "tokens" }, h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Student"),
        h("th", { scope: "col" }, "Id"), h("th", { scope: "col" }, "Token"))), h("tbody", {}, rows)),
      h("div", { class: "actions" },
        csvText ? h("button", { type: "button", id: "tokens-download",
          onclick: () => download(new Blob([csvText], { type: "text/csv" }), `tokens-${today()}.csv`) },
        "Download the tokens (CSV)") : null,
        h("button", { type: "button", class: "secondary", onclick: () => { box.hidden = true; box.replaceChildren(); } },
          "Hide the tokens")));
    box.hidden = false;
    box.scrollIntoView({ block: "nearest" });
  }

  // --- students ------------------------------------------------------------------------------------------

  async function loadStudents() {
    const { api, h } = page();
    let students;
    try {
      students = await api("/api/students");
    } catch (err) {
      $("students-empty").hidden = false;
      $("students-empty").textContent = `Cannot list the students: ${err.message}`;
      return;
    }
    state.students = students;
    const rows = students.map((s) => {
      const facts = [s.active ? "active" : "deactivated", s.has_token ? null : "token revoked"].filter(Boolean);
      return h("tr", { dataset: { id: s.id }, class: s.active ? null : "inactive" },
        h("th", { scope: "row", class: "student" }, s.name),
        h("td", {}, s.external_id || "–"),
        h("td", {}, s.email || "–"),
        h("td", { class: "state" }, facts.join(", ")),
        h("td", { class: "row-actions" },
          h("button", { type: "button", class: "secondary small", onclick: () => act(s, "reissue") },
            s.has_token ? "New token" : "Issue a token"),
          s.has_token ? h("button", { type: "button", class: "secondary small", onclick: () => act(s, "revoke") },
            "Revoke token") : null,
          h("button", { type: "button", class: "secondary small", onclick: () => act(s, s.active ? "deactivate" : "reactivate") },
            s.active ? "Deactivate" : "Reactivate")));
    });
    $("students").tBodies[0].replaceChildren(...rows);
    $("students-empty").hidden = students.length > 0;
    $("students-empty").textContent = "No students yet: add one or import a roster.";
  }

  const CONFIRM = {
    reissue: (s) => `Issue ${s.name} a new token? ${s.has_token ? "Their current token stops working." : ""}`,
    revoke: (s) => `Revoke ${s.name}'s token? It stops working at once, until you issue a new one.`,
    deactivate: (s) => `Deactivate ${s.name}? They can no longer submit; their submissions and results stay.`,
    reactivate: null,
  };

  async function act(student, what) {
    const { api, showBanner } = page();
    const question = CONFIRM[what] && CONFIRM[what](student);
    if (question && !window.confirm(question)) return;
    try {
      if (what === "reissue") {
        const answer = await api(`/api/students/${student.id}/token`, { method: "POST" });
        showTokens([answer], null);
      } else if (what === "revoke") {
        await api(`/api/students/${student.id}/token`, { method: "DELETE" });
      } else {
        await api(`/api/students/${student.id}`, { method: "PATCH", headers: { "Content-Type": "application/json" },
          body: JSON.stringify({ active: what === "reactivate" }) });
      }
    } catch (err) {
      showBanner(`Could not ${what === "reissue" ? "issue a token to" : what} ${student.name}: ${err.message}`);
      return;
    }
    await Promise.all([loadStudents(), loadGradebook()]);
  }

  async function addStudent(event) {
    event.preventDefault();
    const { api, reloadStudentFilter } = page();
    const status = $("add-student-status");
    status.className = "";
    const name = $("new-student-name").value.trim();
    if (!name) {
      status.className = "error";
      status.textContent = "Give the student's name first.";
      $("new-student-name").focus();
      return;
    }
    const body = { name };
    if ($("new-student-id").value.trim()) body.external_id = $("new-student-id").value.trim();
    if ($("new-student-email").value.trim()) body.email = $("new-student-email").value.trim();
    try {
      const created = await api("/api/students", { method: "POST", headers: { "Content-Type": "application/json" },
        body: JSON.stringify(body) });
      status.textContent = `${created.name} added.`;
      for (const id of ["new-student-name", "new-student-id", "new-student-email"]) $(id).value = "";
      showTokens([created], null);
    } catch (err) {
      status.className = "error";
      status.textContent = `Not added: ${err.message}`;
      return;
    }
    await Promise.all([loadStudents(), loadGradebook(), reloadStudentFilter()]);
  }

  // --- a roster ------------------------------------------------------------------------------------------

  async function importRoster(event) {
    event.preventDefault();
    const { api, h, reloadStudentFilter } = page();
    const status = $("roster-status");
    status.className = "";
    const file = $("roster-file").files[0];
    if (!file) {
      status.className = "error";
      status.textContent = "Choose the roster file first.";
      return;
    }
    const form = new FormData();
    form.append("roster", file, file.name);
    status.textContent = "Importing…";
    let answer;
    try {
      answer = await api("/api/students/import", { method: "POST", body: form });
    } catch (err) {
      status.className = "error";
      status.textContent = `Not imported: ${err.message}`;
      $("roster-report").hidden = true;
      return;
    }
    const n = (k) => answer[k].length;
    status.textContent = `${n("added")} added, ${n("skipped")} skipped (on the list already), ${n("invalid")} invalid.`;
    if (n("invalid")) status.className = "error";
    const report = [];
    if (n("invalid")) {
      report.push(h("h3", {}, "Rows not added: fix them and import the file again"),
        h("ul", { class: "roster-invalid" }, answer.invalid.map((p) => h("li", {},
          `Line ${p.line}${p.field ? `, ${p.field}` : ""}: ${p.detail}`))));
    }
    if (n("skipped")) {
      report.push(h("details", { class: "roster-skipped" }, h("summary", {}, `Skipped (${n("skipped")})`),
        h("ul", {}, answer.skipped.map((s) => h("li", {}, `Line ${s.line}: ${s.reason}`)))));
    }
    if (answer.ignored_columns.length) {
      report.push(h("p", { class: "hint" }, `Columns ignored: ${answer.ignored_columns.join(", ")}.`));
    }
    $("roster-report").replaceChildren(...report);
    $("roster-report").hidden = report.length === 0;
    if (n("added")) showTokens(answer.added, answer.tokens_csv);
    await Promise.all([loadStudents(), loadGradebook(), reloadStudentFilter()]);
  }

  // --- the gradebook -------------------------------------------------------------------------------------

  async function loadGradebook() {
    const { api, h, formatScore, formatTime } = page();
    let book;
    try {
      book = await api(`/api/gradebook?choice=${state.choice}`);
    } catch (err) {
      $("gradebook-status").textContent = `Cannot load the gradebook: ${err.message}`;
      return;
    }
    const table = $("gradebook");
    table.tHead.replaceChildren(h("tr", {}, h("th", { scope: "col" }, "Student"), h("th", { scope: "col" }, "Id"),
      book.assignments.map((a) => h("th", { scope: "col", class: "num" }, a))));
    const word = book.choice === "best" ? "best" : "latest";
    table.tBodies[0].replaceChildren(...book.rows.map((row) => h("tr", { dataset: { student: row.name } },
      h("th", { scope: "row", class: "student" }, row.name, row.active ? null : h("span", { class: "tag" }, "deactivated")),
      h("td", {}, row.external_id || "–"),
      book.assignments.map((a) => {
        const cell = row.scores[a];
        if (!cell) return h("td", { class: "num score", dataset: { assignment: a } }, "–");
        return h("td", { class: "num score", dataset: { assignment: a } },
          h("a", { href: `#/submissions/${cell.submission_id}`,
            title: `${word} of ${cell.submissions} submission${cell.submissions === 1 ? "" : "s"}, ${formatTime(cell.submitted_at)}` +
              (cell.status === "graded" ? "" : ` (${cell.status.replace("_", " ")})`) },
          formatScore(cell.score)));
      }))));
    $("gradebook-status").textContent = book.rows.length ? `${book.rows.length} students; each student's ${word} submission.`
      : "No students yet.";
  }

  async function downloadGradebook() {
    const { api, showBanner } = page();
    try {
      const response = await api(`/api/gradebook.csv?choice=${state.choice}`, { raw: true });
      const match = /filename="([^"]+)"/.exec(response.headers.get("Content-Disposition") || "");
      download(await response.blob(), match ? match[1] : `gradebook-${state.choice}.csv`);
    } catch (err) {
      showBanner(`Cannot download the gradebook: ${err.message}`);
    }
  }

  // --- what app.js calls ---------------------------------------------------------------------------------

  function signedIn(me) {
    state.active = me.role === "instructor";
    $("class-section").hidden = !state.active;
    $("gradebook-section").hidden = !state.active;
    if (state.active) { loadStudents(); loadGradebook(); }
  }

  function signedOut() {
    state.active = false;
    $("class-section").hidden = true;
    $("gradebook-section").hidden = true;
    $("token-box").hidden = true;
    $("token-box").replaceChildren();
    $("roster-report").hidden = true;
    $("students").tBodies[0].replaceChildren();
    $("gradebook").tBodies[0].replaceChildren();
  }

  window.graderClass = { signedIn, signedOut, refresh: () => state.active && Promise.all([loadStudents(), loadGradebook()]) };

  document.addEventListener("DOMContentLoaded", () => {
    $("add-student-form").addEventListener("submit", addStudent);
    $("roster-form").addEventListener("submit", importRoster);
    $("class-refresh").addEventListener("click", () => Promise.all([loadStudents(), loadGradebook()]));
    $("gradebook-download").addEventListener("click", downloadGradebook);
    $("gradebook-refresh").addEventListener("click", loadGradebook);
    for (const radio of document.querySelectorAll('input[name="gradebook-choice"]')) {
      radio.addEventListener("change", () => { if (radio.checked) { state.choice = radio.value; loadGradebook(); } });
    }
  });
})();
