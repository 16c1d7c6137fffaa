// shader-grader web page: sign in with a token, submit two shaders, follow the queue, read the result.
// Plain script, no build step. Everything shown from the server goes through textContent (never innerHTML).
// Images need the Authorization header, so they are fetched and shown as blob: URLs.
"use strict";

(() => {
  const TOKEN_KEY = "shader-grader.token";
  const CHOICE_KEY = "shader-grader.choice";
  const PAGE_SIZE = 20;
  const POLL_MS = 1500;
  const PENDING = new Set(["queued", "running"]);
  const STATUS_LABELS = {
    queued: "queued", running: "running", graded: "graded", compile_error: "compile error",
    timeout: "timed out", crashed: "crashed", invalid: "invalid",
  };
  const STAGE_LABELS = { vertex: "Vertex shader", fragment: "Fragment shader", link: "Linking", source: "Sources",
    interface: "Interface" };

  const state = {
    token: null,
    me: null,
    assignments: [],
    profiles: [],
    offset: 0,
    listItems: [],
    detailId: null,
    detail: null,
    voice: null, // whom the open submission's views speak about (voiceOf)
    blobs: new Map(), // image URL -> blob: URL (of the open submission)
    headers: new Map(), // image URL -> its response headers
    pollTimer: null,
    polling: false,
    submitted: null, // the id of the submission this page last sent (its status line follows it: followSubmitted)
  };

  const $ = (id) => document.getElementById(id);

  // --- small helpers -------------------------------------------------------------------------------------

  /** Builds an element: h("p", {class: "x"}, "text", child, ...). Attributes starting with "on" are listeners. */
  function h(tag, attrs, ...children) {
    const el = document.createElement(tag);
    for (const [key, value] of Object.entries(attrs || {})) {
      if (value === null || value === undefined || value === false) continue;
      if (key.startsWith("on")) el.addEventListener(key.slice(2), value);
      else if (key === "class") el.className = value;
      else if (key === "dataset") Object.assign(el.dataset, value);
      else el.setAttribute(key, value === true ? "" : String(value));
    }
    for (const child of children.flat()) {
      if (child === null || child === undefined || child === false) continue;
      el.append(child instanceof Node ? child : String(child));
    }
    return el;
  }

  function formatScore(score) {
    if (score === null || score === undefined) return "–";
    return (Math.round(score * 10) / 10).toString();
  }

  function formatTime(iso) {
    if (!iso) return "–";
    const d = new Date(iso);
    return isNaN(d) ? iso : d.toLocaleString();
  }

  function statusBadge(status) {
    return h("span", { class: `badge status-${status}` }, STATUS_LABELS[status] || status);
  }

  class ApiError extends Error {
    constructor(status, detail) {
      super(detail);
      this.status = status;
    }
  }

  async function api(path, options = {}) {
    const headers = new Headers(options.headers || {});
    if (state.token) headers.set("Authorization", `Bearer ${state.token}`);
    let response;
    try {
      response = await fetch(path, { ...options, headers });
    } catch (err) {
      throw new ApiError(0, `the server does not answer (${err.message})`);
    }
    if (!response.ok) {
      let detail = `${response.status} ${response.statusText}`;
      try {
        const body = await response.json();
        if (body && body.detail) detail = typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail);
      } catch (_) { /* not JSON */ }
      if (response.status === 401 && state.me) expired(detail);
      throw new ApiError(response.status, detail);
    }
    return options.raw ? response : response.json();
  }

  function showBanner(text) {
    const banner = $("banner");
    banner.textContent = text || "";
    banner.hidden = !text;
  }

  // --- signing in ----------------------------------------------------------------------------------------

  async function signIn(token) {
    state.token = token;
    $("whoami").textContent = "Checking the token…";
    let me;
    try {
      me = await api("/api/me");
    } catch (err) {
      state.token = null;
      $("whoami").textContent = err.status === 401 ? "That token is not known to the server." : `Cannot sign in: ${err.message}`;
      return false;
    }
    state.me = me;
    localStorage.setItem(TOKEN_KEY, token);
    document.body.classList.toggle("is-instructor", me.role === "instructor");
    $("whoami").textContent = me.role === "instructor" ? "Signed in as the instructor." : `Signed in as ${me.name}.`;
    if (me.active === false) $("whoami").textContent += " Deactivated by the instructor: you can read your results but not submit.";
    $("token").value = "";
    $("token").placeholder = "paste a token to switch";
    $("token").required = false;
    $("sign-out").hidden = false;
    $("submit-section").hidden = me.active === false;
    $("list-section").hidden = false;
    $("filters").hidden = me.role !== "instructor";
    $("welcome").hidden = true;
    $("list-heading").textContent = me.role === "instructor" ? "All submissions" : "Your submissions";
    showBanner("");
    await Promise.all([loadCatalog(), me.role === "instructor" ? loadStudents() : null]);
    if (window.graderClass) window.graderClass.signedIn(me);
    state.offset = 0;
    await refreshList();
    route();
    return true;
  }

  function signOut(message) {
    localStorage.removeItem(TOKEN_KEY);
    state.token = null;
    state.me = null;
    closeDetail(false);
    stopPolling();
    document.body.classList.remove("is-instructor");
    $("submit-section").hidden = true;
    $("list-section").hidden = true;
    $("sign-out").hidden = true;
    $("welcome").hidden = false;
    $("submit-status").textContent = "";
    for (const stage of ["vertex", "fragment"]) { // the next person at this browser does not see these sources
      $(`${stage}-source`).value = "";
      $(`${stage}-file`).value = "";
      loadedNames[stage] = null;
    }
    state.submitted = null;
    if (window.graderClass) window.graderClass.signedOut();
    $("token").required = true;
    $("token").placeholder = "paste the token you were given";
    $("whoami").textContent = message || "Not signed in.";
  }

  function expired(detail) {
    signOut(`Signed out: ${detail}.`);
    showBanner("The server no longer accepts your token; sign in again.");
  }

  // --- assignments, profiles, students -------------------------------------------------------------------

  async function loadCatalog() {
    const [assignments, profiles] = await Promise.all([api("/api/assignments"), api("/api/profiles")]);
    state.assignments = assignments;
    state.profiles = profiles;
    const saved = JSON.parse(localStorage.getItem(CHOICE_KEY) || "{}");
    const select = $("assignment");
    select.replaceChildren(...assignments.map((a) => h("option", { value: a.name }, `${a.name} — ${a.title}`)));
    if (saved.assignment && assignments.some((a) => a.name === saved.assignment)) select.value = saved.assignment;
    const profile = $("profile");
    profile.replaceChildren(...profiles.map((p) => h("option", { value: p.name }, p.name)));
    profile.value = saved.profile && profiles.some((p) => p.name === saved.profile) ? saved.profile
      : (profiles.some((p) => p.name === "pv227") ? "pv227" : (profiles[0] || {}).name);
    const filter = $("filter-assignment");
    filter.replaceChildren(h("option", { value: "" }, "any"), ...assignments.map((a) => h("option", { value: a.name }, a.name)));
    describeChoice();
  }

  const HIDDEN_VIEWS = {
    nothing: "you see nothing of them",
    pass_fail: "you see one pass/fail for all of them together",
    scores: "you see each one's score",
  };

  function hiddenPolicy(view, releaseAt) {
    let what = HIDDEN_VIEWS[view] || HIDDEN_VIEWS.nothing;
    if (state.me && state.me.role === "instructor") what = what.replace("you see", "students see");
    return releaseAt ? `${what}, from ${formatTime(releaseAt)}` : what;
  }

  // What the student is told about the hidden scenes (result.hidden, see grader/visibility.py).
  function hiddenView(hidden, instructor) {
    if (!hidden) return null;
    const n = `${hidden.scenes} hidden scene${hidden.scenes === 1 ? "" : "s"}`;
    if (instructor) {
      return h("p", { class: "hint", id: "hidden-summary" },
        `Students see of the ${n}: ${HIDDEN_VIEWS[hidden.view].replace("you see ", "")}` +
        (hidden.view !== hidden.chosen ? ` (until ${formatTime(hidden.release_at)}; then ${HIDDEN_VIEWS[hidden.chosen].replace("you see ", "")})` : "") + ".");
    }
    let text;
    if (hidden.view === "pass_fail") {
      text = hidden.passed === null ? `The ${n}: not graded.`
        : `The ${n} together: ${hidden.passed ? "passed" : "not passed"} (each must score at least ${hidden.pass_score}).`;
    } else if (hidden.view === "scores") {
      text = `The ${n} are listed below with their scores only.`;
    } else {
      text = `The ${n} are not shown` + (hidden.chosen !== "nothing" && hidden.release_at
        ? ` until ${formatTime(hidden.release_at)}.` : ".") + " Your score is that of the visible scenes.";
    }
    return h("p", { class: `hidden-summary${hidden.passed === false ? " status-failed" : ""}`, id: "hidden-summary" }, text);
  }

  function describeChoice() {
    const a = state.assignments.find((x) => x.name === $("assignment").value);
    $("assignment-info").textContent = a
      ? `${a.description} ${a.visible_scenes} visible scene${a.visible_scenes === 1 ? "" : "s"}` +
        (a.hidden_scenes ? `, ${a.hidden_scenes} hidden (${hiddenPolicy(a.hidden_view, a.hidden_release)}).` : ".") +
        (a.daily_submissions ? ` At most ${a.daily_submissions} submissions a day (UTC).` : "")
      : "";
    const p = state.profiles.find((x) => x.name === $("profile").value);
    $("profile-info").textContent = p ? p.description : "";
    localStorage.setItem(CHOICE_KEY, JSON.stringify({ assignment: $("assignment").value, profile: $("profile").value }));
  }

  async function loadStudents() {
    const students = await api("/api/students");
    const select = $("filter-student");
    const current = select.value;
    select.replaceChildren(h("option", { value: "" }, "any"), ...students.map((s) => h("option", { value: s.name }, s.name)));
    select.value = current;
  }

  // --- submitting ----------------------------------------------------------------------------------------

  const loadedNames = { vertex: null, fragment: null };

  function wireFileInput(stage) {
    $(`${stage}-file`).addEventListener("change", async (event) => {
      const file = event.target.files[0];
      if (!file) return;
      $(`${stage}-source`).value = await file.text();
      loadedNames[stage] = file.name;
    });
  }

  async function submit(event) {
    event.preventDefault();
    const status = $("submit-status");
    status.className = "";
    state.submitted = null;
    const vertex = $("vertex-source").value;
    const fragment = $("fragment-source").value;
    if (!vertex.trim() || !fragment.trim()) {
      status.className = "error";
      status.textContent = `Paste or upload the ${!vertex.trim() ? "vertex" : "fragment"} shader first.`;
      $(!vertex.trim() ? "vertex-source" : "fragment-source").focus();
      return;
    }
    const form = new FormData();
    form.append("assignment", $("assignment").value);
    form.append("profile", $("profile").value);
    // As files when they came from files, so the result names them the way the student does.
    for (const [stage, text] of [["vertex", vertex], ["fragment", fragment]]) {
      const field = `${stage}_shader`;
      if (loadedNames[stage]) form.append(field, new Blob([text], { type: "text/plain" }), loadedNames[stage]);
      else form.append(field, text);
    }
    const button = $("submit-button");
    button.disabled = true;
    status.textContent = "Sending…";
    try {
      const accepted = await api("/api/submissions", { method: "POST", body: form });
      state.submitted = accepted.id;
      status.textContent = "Submitted: it is in the grading queue.";
      state.offset = 0;
      await refreshList();
      openSubmission(accepted.id);
    } catch (err) {
      status.className = "error";
      status.textContent = `Not submitted: ${err.message}`;
    } finally {
      button.disabled = false;
    }
  }

  /** The status line under the submit button follows the submission it announced until it is done. */
  function followSubmitted(sub) {
    if (!sub || sub.id !== state.submitted) return;
    const status = $("submit-status");
    if (sub.status === "queued") {
      status.textContent = "Submitted: it is in the grading queue.";
    } else if (sub.status === "running") {
      status.textContent = "Submitted: being graded now…";
    } else {
      state.submitted = null;
      status.className = sub.status === "graded" ? "" : "error";
      status.textContent = sub.status === "graded" ? `Graded: ${formatScore(sub.score)} / 100 (the result is below).`
        : `Done: ${STATUS_LABELS[sub.status] || sub.status} (see the result below).`;
    }
  }

  // --- the list ------------------------------------------------------------------------------------------

  function listQuery() {
    const params = new URLSearchParams({ limit: PAGE_SIZE, offset: state.offset });
    if (state.me && state.me.role === "instructor") {
      for (const [key, id] of [["assignment", "filter-assignment"], ["student", "filter-student"], ["status", "filter-status"]]) {
        if ($(id).value) params.set(key, $(id).value);
      }
    }
    return params;
  }

  async function refreshList() {
    if (!state.me) return;
    let page;
    try {
      page = await api(`/api/submissions?${listQuery()}`);
    } catch (err) {
      if (err.status !== 401) showBanner(`Cannot list submissions: ${err.message}`);
      return;
    }
    state.listItems = page.items;
    followSubmitted(page.items.find((s) => s.id === state.submitted));
    const instructor = state.me.role === "instructor";
    const rows = page.items.map((s) => h("tr", { class: s.id === state.detailId ? "current" : null, dataset: { id: s.id, status: s.status } },
      h("td", {}, h("time", { datetime: s.created_at }, formatTime(s.created_at))),
      instructor ? h("td", { class: "student" }, s.student === null ? h("em", {}, "instructor") : s.student) : null,
      h("td", {}, s.assignment),
      h("td", {}, s.profile),
      h("td", {}, statusBadge(s.status)),
      h("td", { class: "num score" }, PENDING.has(s.status) ? "…" : formatScore(s.score)),
      h("td", {}, h("a", { href: `#/submissions/${s.id}`, class: "open", "aria-label": `Open the ${s.assignment} submission of ${formatTime(s.created_at)}` }, "Open")),
    ));
    $("submissions").tBodies[0].replaceChildren(...rows);
    $("list-empty").hidden = page.items.length > 0;
    const first = page.total ? page.offset + 1 : 0;
    $("list-count").textContent = `${first}–${page.offset + page.items.length} of ${page.total}`;
    $("newer").disabled = page.offset === 0;
    $("older").disabled = page.offset + page.items.length >= page.total;
    schedulePoll();
  }

  // --- polling -------------------------------------------------------------------------------------------

  function needsPolling() {
    return state.listItems.some((s) => PENDING.has(s.status)) || (state.detail && PENDING.has(state.detail.status));
  }

  function schedulePoll() {
    if (state.pollTimer || !state.me || !needsPolling()) return;
    state.pollTimer = setTimeout(async () => {
      state.pollTimer = null;
      if (state.polling) return;
      state.polling = true;
      try {
        await refreshList();
        if (state.detail && PENDING.has(state.detail.status)) await loadDetail(state.detailId);
      } finally {
        state.polling = false;
        schedulePoll();
      }
    }, POLL_MS);
  }

  function stopPolling() {
    clearTimeout(state.pollTimer);
    state.pollTimer = null;
  }

  // --- one submission ------------------------------------------------------------------------------------

  function openSubmission(id) {
    const hash = `#/submissions/${id}`;
    if (location.hash === hash) route();
    else location.hash = hash;
  }

  function route() {
    const match = /^#\/submissions\/([0-9a-f]{32})$/.exec(location.hash);
    if (!state.me) return;
    if (match) {
      if (match[1] !== state.detailId) showDetail(match[1]);
    } else closeDetail(false);
  }

  function releaseBlobs() {
    for (const url of state.blobs.values()) URL.revokeObjectURL(url);
    state.blobs.clear();
    state.headers.clear();
  }

  async function showDetail(id) {
    releaseBlobs();
    state.detailId = id;
    state.detail = null;
    $("detail").replaceChildren(h("p", { class: "hint" }, "Loading…"));
    $("announce").textContent = "";
    $("detail-section").hidden = false;
    $("detail-heading").textContent = "Submission";
    markCurrentRow();
    await loadDetail(id);
    $("detail-heading").focus();
  }

  function closeDetail(updateHash = true) {
    releaseBlobs();
    state.detailId = null;
    state.detail = null;
    $("detail-section").hidden = true;
    $("detail").replaceChildren();
    markCurrentRow();
    if (updateHash && location.hash) history.pushState(null, "", location.pathname + location.search);
  }

  function markCurrentRow() {
    for (const row of $("submissions").tBodies[0].rows) row.classList.toggle("current", row.dataset.id === state.detailId);
  }

  async function loadDetail(id) {
    let sub;
    try {
      sub = await api(`/api/submissions/${id}`);
    } catch (err) {
      if (id === state.detailId) $("detail").replaceChildren(h("p", { class: "error" }, `Cannot open this submission: ${err.message}`));
      return;
    }
    if (id !== state.detailId) return; // another one was opened meanwhile
    const before = state.detail;
    state.detail = sub;
    followSubmitted(sub);
    // Re-render while it waits (queue position changes) and once when it finishes; not again after that.
    if (!before || PENDING.has(before.status) || before.status !== sub.status) renderDetail(sub);
    if (before && PENDING.has(before.status) && !PENDING.has(sub.status)) {
      $("announce").textContent = `${voiceOf(sub).title} ${sub.assignment} submission is done: ${STATUS_LABELS[sub.status] || sub.status}, ` +
        `score ${formatScore(sub.score)} out of 100.`;
    }
    schedulePoll();
  }

  /** Whom the views speak about: "you" to the student, and to the instructor the student, by name ("their"). */
  function voiceOf(sub) {
    if (state.me.role !== "instructor" || !sub || sub.student === null || sub.student === undefined) {
      return { own: true, possessive: "your", Possessive: "Your", mine: "yours", Mine: "Yours", title: "Your" };
    }
    return { own: false, possessive: "their", Possessive: "Their", mine: "theirs", Mine: "Theirs", title: `${sub.student}'s` };
  }

  /** The voice of the submission being shown (renderDetail sets it). */
  function voice() {
    return state.voice || voiceOf(null);
  }

  function renderDetail(sub) {
    const instructor = state.me.role === "instructor";
    state.voice = voiceOf(sub);
    const result = sub.result;
    $("detail-heading").textContent = `${sub.assignment} · ${formatTime(sub.created_at)}`;
    const facts = h("dl", { class: "facts" },
      instructor ? [h("dt", {}, "Student"), h("dd", {}, sub.student === null ? "(the instructor)" : sub.student)] : null,
      h("dt", {}, "Assignment"), h("dd", {}, sub.assignment),
      h("dt", {}, "Profile"), h("dd", {}, sub.profile),
      h("dt", {}, "Status"), h("dd", { id: "detail-status" }, statusBadge(sub.status), pendingNote(sub)),
      h("dt", {}, "Score"), h("dd", { class: "score", id: "detail-score" }, PENDING.has(sub.status) ? "not yet" : `${formatScore(sub.score)} / 100`),
      h("dt", {}, "Submitted"), h("dd", {}, formatTime(sub.created_at)),
      sub.finished_at ? [h("dt", {}, "Finished"), h("dd", {}, formatTime(sub.finished_at))] : null,
      result && result.matched_model ? [h("dt", {}, `${state.voice.Possessive} images match`), h("dd", { id: "detail-model" }, matchedModel(result))] : null,
    );
    const parts = [facts];
    if (result && result.message && result.status !== "compile_error") {
      parts.push(h("p", { class: `message status-${result.status}` }, result.message));
    }
    if (result && result.compile) {
      const diagnostics = [...(result.compile.errors || []), ...(result.compile.warnings || [])];
      if (result.status === "compile_error") parts.push(compileView(sub, diagnostics, true, result.compile.binds_with || []));
      else if (diagnostics.length) {
        parts.push(h("details", { class: "warnings" }, h("summary", {}, `Warnings (${diagnostics.length})`), compileView(sub, diagnostics, false)));
      }
    }
    if (result && result.hidden) parts.push(hiddenView(result.hidden, instructor));
    if (result && result.scenes && result.scenes.length) {
      parts.push(h("h3", {}, "Scenes"));
      parts.push(h("div", { class: "scenes" }, result.scenes.map((scene) => sceneView(scene, instructor))));
    }
    $("detail").replaceChildren(...parts);
  }

  /** The matched lighting model: shading and specular apart, an "undetermined" part explained. */
  function matchedModel(result) {
    const shading = result.matched_shading, specular = result.matched_specular;
    if (!shading || !specular) return result.matched_model; // a result from before the parts existed
    const part = (value, what) => (value === "undetermined" ? `${what} undetermined` : `${value} ${what}`);
    const text = `${part(shading, "shading")}, ${part(specular, "specular")}`;
    if (shading !== "undetermined" && specular !== "undetermined") return text;
    return [text, h("span", { class: "hint" }, " (the scenes cannot tell it apart, or their diagnoses disagree)")];
  }

  function pendingNote(sub) {
    if (sub.status === "queued") {
      const ahead = sub.queue_position;
      return h("span", { class: "hint" }, ahead ? ` ${ahead} submission${ahead === 1 ? "" : "s"} ahead of ${voiceOf(sub).mine}` : " next in line");
    }
    if (sub.status === "running") return h("span", { class: "hint" }, " being graded now…");
    return null;
  }

  // --- compile errors: the source with the offending lines marked ----------------------------------------

  function compileView(sub, diagnostics, failed, bindsWith = []) {
    const sources = {
      vertex: { text: sub.vertex_shader, name: sub.vertex_name },
      fragment: { text: sub.fragment_shader, name: sub.fragment_name },
    };
    const byStage = new Map();
    const general = [];
    for (const d of diagnostics) {
      const src = sources[d.stage];
      const lines = src && src.text ? src.text.split(/\r?\n/) : [];
      if (src && d.line && d.line >= 1 && d.line <= lines.length) {
        if (!byStage.has(d.stage)) byStage.set(d.stage, []);
        byStage.get(d.stage).push(d);
      } else general.push(d);
    }
    const box = h("section", { class: "compile", "aria-label": failed ? "Compile errors" : "Compiler warnings" });
    const errors = diagnostics.filter((d) => (d.severity || "error") === "error");
    if (failed && errors.length && errors.every((d) => d.stage === "interface")) {
      // It compiled: the names, types or layout do not match what the course's framework feeds it.
      box.append(h("h3", {}, "The program does not match the course's interface"),
        h("p", { class: "hint" }, `It compiles, but the grader cannot feed it the ${sub.profile} profile's data: ` +
          (errors.length === 1 ? "1 problem, listed below." : `${errors.length} problems, listed below.`)));
      if (bindsWith.length) {
        box.append(h("p", { class: "binds-with" }, `It matches the ${bindsWith.map((n) => `"${n}"`).join(" and ")} ` +
          `profile: submit it again with that interface profile (--profile ${bindsWith[0]}).`));
      }
    } else if (failed) {
      const count = groupDiagnostics(diagnostics).filter((d) => d.severity === "error").length;
      box.append(h("h3", {}, "The shaders did not compile"),
        h("p", { class: "hint" }, count === 1 ? "1 error; the line is marked below." : `${count} errors; the lines are marked below.`));
    }
    for (const d of groupDiagnostics(general)) {
      box.append(h("div", { class: `diagnostic general ${d.severity || "error"}` },
        h("strong", {}, `${STAGE_LABELS[d.stage] || d.stage || "Program"}${d.line ? `, line ${d.line}` : ""}: `),
        h("span", { class: "severity" }, `${d.severity || "error"}: `),
        h("span", { class: "message-text" }, d.message || ""),
        d.source_line ? h("pre", { class: "source-line" }, d.source_line) : null));
    }
    for (const stage of ["vertex", "fragment"]) {
      if (byStage.has(stage)) box.append(sourceListing(stage, sources[stage], byStage.get(stage)));
    }
    return box;
  }

  /** Merges consecutive diagnostics at the same place (a compiler's "candidates are:" continuation lines). */
  function groupDiagnostics(diagnostics) {
    const groups = [];
    for (const d of diagnostics) {
      const severity = d.severity || "error";
      const last = groups[groups.length - 1];
      if (last && last.stage === d.stage && last.line === d.line && last.column === d.column && last.severity === severity) {
        last.message = `${last.message}\n${d.message || ""}`;
      } else groups.push({ ...d, severity, message: d.message || "" });
    }
    return groups;
  }

  function sourceListing(stage, source, diagnostics) {
    const lines = source.text.split(/\r?\n/);
    const at = new Map();
    for (const d of groupDiagnostics(diagnostics)) {
      if (!at.has(d.line)) at.set(d.line, []);
      at.get(d.line).push(d);
    }
    const rows = [];
    lines.forEach((text, i) => {
      const n = i + 1;
      const here = at.get(n);
      const severity = here ? (here.some((d) => (d.severity || "error") === "error") ? "error" : "warning") : null;
      rows.push(h("div", { class: severity ? `line marked ${severity}` : "line", id: here ? `${stage}-line-${n}` : null },
        h("span", { class: "ln", "aria-hidden": "true" }, String(n)),
        h("code", { class: "src" }, text || " ")));
      for (const d of here || []) {
        const caret = d.column && d.column >= 1 ? text.slice(0, d.column - 1).replace(/[^\t]/g, " ") + "^" : "";
        rows.push(h("div", { class: `annotation ${d.severity || "error"}`, role: "note" },
          h("span", { class: "ln", "aria-hidden": "true" }, ""),
          h("span", { class: "note-body" },
            caret ? h("code", { class: "caret", "aria-hidden": "true" }, caret) : null,
            h("span", { class: "note-text" },
              h("span", { class: "severity" }, `line ${n}${d.column ? `, column ${d.column}` : ""} — ${d.severity || "error"}: `),
              d.message || ""))));
      }
    });
    const listing = h("div", { class: "listing", tabindex: "0", "aria-label": `${STAGE_LABELS[stage]} source with the reported lines marked` }, rows);
    // Show the first marked line when the listing is long.
    requestAnimationFrame(() => {
      const first = listing.querySelector(".marked");
      if (first && listing.scrollHeight > listing.clientHeight) listing.scrollTop = Math.max(0, first.offsetTop - listing.clientHeight / 3);
    });
    const named = source.name && source.name.toLowerCase() !== `${stage} shader`;
    return h("figure", { class: "source" },
      h("figcaption", {}, STAGE_LABELS[stage], named ? h("span", { class: "hint" }, ` (${source.name})`) : null), listing);
  }

  // --- scenes --------------------------------------------------------------------------------------------

  function sceneView(scene, instructor) {
    const hidden = scene.visibility === "hidden";
    const head = h("header", { class: "scene-head" },
      h("h4", {}, hidden && !instructor ? "Hidden scene" : scene.name,
        hidden && instructor ? h("span", { class: "tag" }, "hidden") : null),
      h("p", { class: "scene-score" }, h("span", { class: "value" }, formatScore(scene.score)), " / 100",
        scene.weight !== undefined && scene.weight !== 1 ? h("span", { class: "hint" }, ` (weight ${scene.weight})`) : null));
    const card = h("article", { class: `scene${hidden ? " hidden-scene" : ""}`, dataset: { scene: scene.name } }, head);
    if (hidden && !instructor) {
      card.append(h("p", { class: "hint" }, "This scene is hidden: only its score is shown."));
      return card;
    }
    if (scene.diagnosis) {
      const dg = scene.diagnosis;
      card.append(h("div", { class: "diagnosis", role: "note" },
        h("p", {}, h("strong", {}, dg.title || dg.mistake_id || "Likely mistake")),
        dg.hint ? h("p", {}, dg.hint) : null,
        dg.alternatives && dg.alternatives.length
          ? h("p", { class: "hint" }, `Also possible: ${dg.alternatives.map((a) => (typeof a === "string" ? a : a.title || a.mistake_id)).join("; ")}`) : null));
    }
    if (scene.notes && scene.notes.length) card.append(h("ul", { class: "notes" }, scene.notes.map((n) => h("li", {}, n))));
    const images = scene.images || {};
    if (images.reference || images.student) {
      const row = imageRow(scene, images);
      card.append(row,
        h("p", { class: "hint legend" }, `Difference: black where ${voice().possessive} image matches the reference; the brighter, the larger the error.`),
        compareView(scene, images));
      if (!hidden) attachProbe(row, scene);
    }
    if (scene.terms) card.append(termsView(scene));
    if (scene.metrics) card.append(metricsView(scene.metrics));
    return card;
  }

  // onHeaders(headers) is called once per URL with the response headers (the FLIP map's mean is one).
  function loadImage(img, url, onHeaders) {
    if (!url) return;
    const show = (blobUrl) => { img.src = blobUrl; };
    if (state.blobs.has(url)) { show(state.blobs.get(url)); if (onHeaders) onHeaders(state.headers.get(url)); return; }
    const owner = state.detailId;
    api(url, { raw: true })
      .then((response) => response.blob().then((blob) => [blob, response.headers]))
      .then(([blob, headers]) => {
        if (owner !== state.detailId) return;
        const blobUrl = state.blobs.get(url) || URL.createObjectURL(blob);
        state.blobs.set(url, blobUrl);
        state.headers.set(url, headers);
        show(blobUrl);
        if (onHeaders) onHeaders(headers);
      })
      .catch((err) => {
        img.alt = `${img.alt} (could not be loaded: ${err.message})`;
        img.classList.add("broken");
      });
  }

  function imageFigure(caption, url, alt, kind) {
    const img = h("img", { alt, width: 320, height: 240, dataset: { kind } });
    loadImage(img, url);
    return h("figure", { class: `shot shot-${kind}` }, img, h("figcaption", {}, caption));
  }

  function imageRow(scene, images) {
    const v = voice();
    const diff = imageFigure("Difference (error heatmap)", images.diff, `Difference between the reference and ${v.possessive} render of ${scene.name}`, "diff");
    const row = h("div", { class: "shots" },
      imageFigure("Reference", images.reference, `Reference render of ${scene.name}`, "reference"),
      imageFigure(v.Mine, images.student, `${v.Possessive} render of ${scene.name}`, "student"),
      diff);
    if (images.flip) {
      const diffImg = diff.querySelector("img");
      const caption = diff.querySelector("figcaption");
      const toggle = h("button", {
        type: "button", class: "secondary small", "aria-pressed": "false",
        onclick: () => {
          const flip = toggle.getAttribute("aria-pressed") !== "true";
          toggle.setAttribute("aria-pressed", String(flip));
          toggle.textContent = flip ? "Show error heatmap" : "Show FLIP map";
          caption.firstChild.textContent = flip ? "Difference (FLIP perceptual map)" : "Difference (error heatmap)";
          diffImg.dataset.kind = flip ? "flip" : "diff";
          loadImage(diffImg, flip ? images.flip : images.diff, (headers) => {
            const mean = flip && headers ? headers.get("X-FLIP-Mean") : null;
            if (mean !== null && diffImg.dataset.kind === "flip") {
              caption.firstChild.textContent = `Difference (FLIP perceptual map, mean ${Number(mean).toPrecision(3)})`;
            }
          });
        },
      }, "Show FLIP map");
      caption.append(" ", toggle);
    }
    return row;
  }

  function compareView(scene, images) {
    const v = voice();
    const under = h("img", { alt: `${v.Possessive} render of ${scene.name}`, width: 320, height: 240, dataset: { kind: "student" } });
    const over = h("img", { alt: `Reference render of ${scene.name}`, width: 320, height: 240, class: "over", dataset: { kind: "reference" } });
    loadImage(under, images.student);
    loadImage(over, images.reference);
    const divider = h("div", { class: "divider", "aria-hidden": "true" });
    const stack = h("div", { class: "stack" }, under, over, divider);
    const id = `wipe-${scene.name.replace(/[^A-Za-z0-9_-]/g, "_")}`;
    const mine = v.mine;
    const readout = h("output", { for: id, class: "hint" });
    const slider = h("input", { type: "range", id, min: 0, max: 100, value: 50, step: 1 });
    const apply = () => {
      const v = Number(slider.value);
      over.style.clipPath = `inset(0 ${100 - v}% 0 0)`;
      divider.style.left = `${v}%`;
      divider.hidden = v === 0 || v === 100;
      readout.textContent = v === 100 ? "reference only" : v === 0 ? `${mine} only` : `reference on the left ${v}%, ${mine} on the right`;
      slider.setAttribute("aria-valuetext", readout.textContent);
    };
    slider.addEventListener("input", apply);
    const flip = h("button", {
      type: "button", class: "secondary small",
      onclick: () => { slider.value = Number(slider.value) >= 50 ? 0 : 100; apply(); },
    }, `Flip reference / ${v.mine}`);
    apply();
    return h("details", { class: "compare" },
      h("summary", {}, `Compare: slide or flip between the reference and ${v.mine}`),
      h("div", { class: "compare-body" }, stack,
        h("div", { class: "compare-controls" },
          h("label", { for: id }, `Reference ⟷ ${v.mine}`), slider, readout, flip)));
  }

  function metricsView(m) {
    const pct = (x) => (x === null || x === undefined ? "–" : `${(x * 100).toFixed(2)} %`);
    const num = (x) => (x === null || x === undefined ? "–" : Number(x).toPrecision(3));
    const rows = [
      ["Pixels over the threshold", pct(m.fraction_over_threshold)],
      ["Mean error (edge tolerant)", num(m.tolerant_mean_error)],
      ["Largest error (edge tolerant)", num(m.tolerant_max_error)],
      ...(m.flip_mean === null || m.flip_mean === undefined ? [] : [["Mean FLIP", num(m.flip_mean)]]),
      ["Silhouette mismatch", pct(m.tolerant_coverage_mismatch_fraction ?? m.coverage_mismatch_fraction)],
      ["NaN / Inf pixels", `${m.nan_pixels ?? 0} / ${m.inf_pixels ?? 0}`],
    ];
    return h("details", { class: "metrics" }, h("summary", {}, "Measurements"),
      h("table", {}, h("tbody", {}, rows.map(([k, v]) => h("tr", {}, h("th", { scope: "row" }, k), h("td", { class: "num" }, v))))));
  }

  // What the instructor's class sections (class.js) use of this page.
  window.graderPage = {
    api, h, formatScore, formatTime, statusBadge, showBanner, reloadStudentFilter: () => loadStudents(),
    openSubmission: (id) => openSubmission(id),
  };

  // --- lighting terms (result.scenes[].terms, docs/terms.md) --------------------------------------------

  const VERDICT_CLASS = { "as reference": "ok", absent: "ok", "not seen": "muted" };

  function termsView(scene) {
    const t = scene.terms;
    const fmt = (x) => (x === null || x === undefined ? "–" : Number(x).toFixed(2));
    // counterparts (light where the reference has none) are listed only when present
    const shown = (t.terms || []).filter((term) => !(term.verdict === "absent"));
    const rows = shown.map((term) => h("tr", { class: `term verdict-${VERDICT_CLASS[term.verdict] || "off"}`, dataset: { term: term.id } },
      h("th", { scope: "row" }, term.title || term.id),
      h("td", { class: "num share" }, fmt(term.share),
        term.verdict === "coloured" && term.channels ? h("span", { class: "hint" }, ` (r/g/b ${term.channels.map(fmt).join(" / ")})`) : null),
      h("td", { class: "verdict" }, term.verdict),
      h("td", {}, term.sentence || "")));
    const parts = [h("summary", {}, `Lighting terms: ${t.summary || ""}`),
      h("p", { class: "hint" }, `${voice().Possessive} image explained as a sum of the reference's lighting terms: each term's share ` +
        "(1 = as in the reference) comes from a least-squares fit that changes as few terms as it can."),
      h("table", { class: "terms" },
        h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Reference term"), h("th", { scope: "col", class: "num" }, `${voice().Possessive} share`),
          h("th", { scope: "col" }, "Verdict"), h("th", { scope: "col" }, "What it means"))),
        h("tbody", {}, rows)),
      h("p", { class: "residual-sentence" }, t.residual || "")];
    if (scene.images && scene.images.residual) {
      parts.push(h("div", { class: "shots" }, imageFigure(`Residual: red where ${voice().mine} is brighter than any combination of the terms, blue where darker`,
        scene.images.residual, `Residual of the lighting-term fit of ${scene.name}`, "residual")));
    }
    return h("details", { class: "terms-view", open: (t.blamed || []).length > 0 }, parts);
  }

  // --- pixel probe: click a pixel of a visible scene's image ---------------------------------------------

  function attachProbe(row, scene) {
    const panel = h("div", { class: "probe", role: "region", "aria-live": "polite", "aria-label": `Pixel probe of ${scene.name}` },
      h("p", { class: "hint" }, `Click a pixel of the reference or of ${voice().possessive} image to see the lighting there.`));
    for (const img of row.querySelectorAll("img[data-kind='reference'], img[data-kind='student']")) {
      img.classList.add("probe-target");
      img.title = "Click to probe this pixel";
      img.addEventListener("click", (event) => {
        const rect = img.getBoundingClientRect();
        const x = Math.floor((event.clientX - rect.left) * img.naturalWidth / rect.width);
        const y = Math.floor((event.clientY - rect.top) * img.naturalHeight / rect.height);
        if (!(x >= 0 && y >= 0 && x < img.naturalWidth && y < img.naturalHeight)) return;
        probePixel(panel, scene, x, y);
      });
    }
    row.after(panel);
  }

  async function probePixel(panel, scene, x, y) {
    const owner = state.detailId;
    panel.replaceChildren(h("p", { class: "hint" }, `Probing pixel (${x}, ${y})…`));
    let answer;
    try {
      answer = await api(`/api/submissions/${owner}/scenes/${encodeURIComponent(scene.name)}/probe?x=${x}&y=${y}`);
    } catch (err) {
      if (owner === state.detailId) panel.replaceChildren(h("p", { class: "error" }, `Cannot probe this pixel: ${err.message}`));
      return;
    }
    if (owner !== state.detailId) return;
    panel.replaceChildren(...probeView(answer));
  }

  function probeView(a) {
    const num = (v) => (v === null || v === undefined ? "–" : Number(v).toFixed(3));
    const vec = (v) => (v ? `(${v.map(num).join(", ")})` : "–");
    const swatch = (v) => {  // coloured through the CSSOM: the page's CSP allows no inline style attributes
      const el = h("span", { class: "swatch", "aria-hidden": "true" });
      if (v) el.style.backgroundColor = `rgb(${v.map((c) => Math.round(Math.min(1, Math.max(0, c)) * 255)).join(",")})`;
      return el;
    };
    const out = [h("h5", {}, `Pixel (${a.x}, ${a.y})`),
      h("dl", { class: "probe-values" },
        h("dt", {}, "Reference"), h("dd", { id: "probe-reference" }, swatch(a.reference), " ", vec(a.reference)),
        h("dt", {}, voice().Mine), h("dd", { id: "probe-student" }, swatch(a.student), " ", vec(a.student)),
        a.surface ? [h("dt", {}, "Oracle (float64)"), h("dd", { id: "probe-oracle" }, swatch(a.surface.colour), " ", vec(a.surface.colour))] : null)];
    const s = a.surface;
    if (!s) {
      out.push(h("p", { class: "hint" }, "No surface under this pixel's centre: background."));
      return out;
    }
    out.push(h("p", { class: "hint" }, `Surface point (world space) P = ${vec(s.P)}, normal N = ${vec(s.N)}, ` +
      `view vector V = ${vec(s.V)}` + (s.shading === "phong" ? "." : s.shading === "flat"
        ? "; flat shading: lit at the triangle's last vertex." : "; Gouraud shading: the colour interpolates its vertices' colours.")));
    const specular = s.lights.some((l) => l.cos_beta !== undefined);
    const phong = s.specular_model === "phong";
    const head = ["Light", "L", "N·L", "attenuation", "spot factor",
      ...(specular ? [phong ? "R" : "H", phong ? "R·V" : "N·H", "specular factor"] : []),
      "diffuse", ...(specular ? ["specular"] : [])];
    const rows = s.lights.map((l) => h("tr", {},
      h("th", { scope: "row" }, `${l.index} (${l.type})`), h("td", {}, vec(l.L)), h("td", { class: "num" }, num(l.N_dot_L)),
      h("td", { class: "num" }, num(l.attenuation)),
      h("td", { class: "num" }, l.spot_cos === undefined ? num(l.spot_factor)
        : `${num(l.spot_factor)} (cos ${num(l.spot_cos)} ${l.inside_cone ? ">" : "≤"} ${num(l.spot_cos_cutoff)})`),
      ...(specular ? [h("td", {}, vec(l.R || l.H)), h("td", { class: "num" }, num(l.cos_beta)),
        h("td", { class: "num" }, l.lit ? num(l.specular_factor) : "0 (N·L ≤ 0)")] : []),
      h("td", {}, vec(l.diffuse)), ...(specular ? [h("td", {}, vec(l.specular))] : [])));
    out.push(h("div", { class: "table-wrap" }, h("table", { class: "probe-lights" },
      h("thead", {}, h("tr", {}, head.map((c) => h("th", { scope: "col" }, c)))), h("tbody", {}, rows))));
    if (s.terms && s.terms.ambient) out.push(h("p", { class: "hint" }, `Ambient term: ${vec(s.terms.ambient)}.`));
    return out;
  }

  // --- wiring --------------------------------------------------------------------------------------------

  document.addEventListener("DOMContentLoaded", () => {
    $("token-form").addEventListener("submit", async (event) => {
      event.preventDefault();
      const token = $("token").value.trim();
      if (!token) { $("whoami").textContent = "Paste your token first."; return; }
      await signIn(token);
    });
    $("sign-out").addEventListener("click", () => { signOut(); history.replaceState(null, "", location.pathname); });
    $("assignment").addEventListener("change", describeChoice);
    $("profile").addEventListener("change", describeChoice);
    wireFileInput("vertex");
    wireFileInput("fragment");
    for (const stage of ["vertex", "fragment"]) {
      // Typed or pasted text no longer is the uploaded file's content, but keep its name for the result.
      $(`${stage}-source`).addEventListener("input", () => { if (!$(`${stage}-source`).value) loadedNames[stage] = null; });
    }
    $("submit-form").addEventListener("submit", submit);
    $("refresh").addEventListener("click", () => refreshList());
    for (const id of ["filter-assignment", "filter-student", "filter-status"]) {
      $(id).addEventListener("change", () => { state.offset = 0; refreshList(); });
    }
    $("newer").addEventListener("click", () => { state.offset = Math.max(0, state.offset - PAGE_SIZE); refreshList(); });
    $("older").addEventListener("click", () => { state.offset += PAGE_SIZE; refreshList(); });
    $("close-detail").addEventListener("click", () => closeDetail(true));
    window.addEventListener("hashchange", route);
    const saved = localStorage.getItem(TOKEN_KEY);
    if (saved) signIn(saved);
  });
})();
