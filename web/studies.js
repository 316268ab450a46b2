// PA10 servo lab dashboard: the Studies section (parameter sweeps) against /api/studies.
// Loaded after app.js, whose helpers it uses: $, el, api, num, fmtTime, errorText, fetchFigure, showBlob.
"use strict";

const STUDY_POLL_ACTIVE_MS = 1500; // refresh period while a study is queued or running [ms]
const STUDY_POLL_IDLE_MS = 8000;   // refresh period otherwise [ms]
const STUDY_ACTIVE = new Set(["queued", "running"]);
const STUDY_ID_RE = /^[0-9a-f]{32}$/;
// metric columns the study table shows besides the figure's metric (when the study has them)
const STUDY_METRIC_HINTS = [/^final_error_px$/, /^settle_time_s$/, /^motion_share\./, /^joint_ranges\.[a-z0-9]+\.max_excursion_deg$/];

const studies = {
  list: [],            // GET /api/studies (newest first)
  openId: null,        // the study shown in the detail card
  detail: null,        // GET /api/studies/{id}
  table: null,         // GET /api/studies/{id}/table?format=json
  sort: { col: "index", dir: 1 },
  timer: null,
  lastDone: -1,        // runs done when the figure was last drawn
  figureKey: "",       // the figure's query when it was last drawn
};

/** A value of a study table cell as text: numbers by num(), lists as [a, b]. */
function studyCell(v) {
  if (v === null || v === undefined) return "—";
  if (typeof v === "number") return num(v);
  if (Array.isArray(v)) return `[${v.map(studyCell).join(", ")}]`;
  if (typeof v === "object") return JSON.stringify(v);
  return String(v);
}

/** "a, b, [1, 2]" → [a, b, [1, 2]]: comma-separated JSON values (strings kept as text). */
function parseValues(text) {
  const out = [];
  let depth = 0, start = 0;
  const src = String(text || "");
  for (let i = 0; i <= src.length; i++) {
    const c = src[i];
    if (c === "[" || c === "{") depth++;
    else if (c === "]" || c === "}") depth--;
    else if ((c === "," && depth === 0) || i === src.length) {
      const part = src.slice(start, i).trim();
      start = i + 1;
      if (!part) continue;
      try { out.push(JSON.parse(part)); } catch { out.push(part); }
    }
  }
  return out;
}

function studyMessage(kind, text, node = $("study-msg")) {
  node.className = `msg ${kind}`;
  node.textContent = text;
}

async function loadStudyPresets() {
  const select = $("s-preset");
  try {
    const presets = await api("GET", "/api/presets");
    const names = (Array.isArray(presets) ? presets : presets.presets || []).map((p) => p.name);
    select.replaceChildren(...names.map((n) => el("option", { value: n, selected: n === "case3" }, n)));
  } catch (err) {
    studyMessage("bad", `presets unavailable: ${err.message}`);
  }
}

/** The spec the form describes (POST /api/studies body). */
function studySpecFromForm() {
  const grid = {};
  const f1 = $("s-field1").value.trim();
  const f2 = $("s-field2").value.trim();
  if (f1) grid[f1] = parseValues($("s-values1").value);
  if (f2) grid[f2] = parseValues($("s-values2").value);
  return {
    name: $("s-name").value.trim() || "sweep",
    base: {
      preset: $("s-preset").value,
      overrides: { feature_source: $("s-source").value, duration_s: Number($("s-duration").value) },
    },
    grid,
    repeats: Number($("s-repeats").value),
    backend: $("s-backend").value,
  };
}

async function startStudy(event) {
  event.preventDefault();
  const button = $("study-start");
  button.disabled = true;
  studyMessage("", "checking every run …");
  try {
    const created = await api("POST", "/api/studies", studySpecFromForm());
    studyMessage("ok", `study started: ${created.n_runs} runs`);
    await refreshStudies();
    openStudy(created.id);
  } catch (err) {
    studyMessage("bad", err.status === 422 ? `refused: ${err.message}` : err.message);
  } finally {
    button.disabled = false;
  }
}

function progressText(p) {
  if (!p) return "";
  const eta = p.eta_s !== null && p.eta_s !== undefined ? `, ~${Math.round(p.eta_s)} s left` : "";
  const failed = p.failed ? `, ${p.failed} failed` : "";
  return `${p.done}/${p.total} done${failed}${eta}`;
}

function progressBar(p) {
  const share = p && p.total ? p.done / p.total : 0;
  return el("div", { class: "progress", title: progressText(p) },
    el("div", { class: "bar", style: `width: ${(100 * share).toFixed(1)}%` }),
    el("span", {}, progressText(p)));
}

function studyActions(s) {
  const open = el("button", { type: "button", class: "button small", onclick: () => openStudy(s.id) }, "open");
  return el("span", { class: "actions" }, open);
}

function renderStudies() {
  const body = $("studies-body");
  body.replaceChildren(...studies.list.map((s) => el("tr", { class: s.id === studies.openId ? "current" : null, dataset: { id: s.id } },
    el("td", { title: s.id }, s.name, " ", el("code", {}, s.id.slice(0, 8))),
    el("td", {}, el("span", { class: `badge ${s.status}` }, s.status)),
    el("td", {}, progressBar(s.progress)),
    el("td", {}, s.backend),
    el("td", { class: "nowrap" }, typeof fmtTime === "function" ? fmtTime(s.created_at) : s.created_at),
    el("td", {}, studyActions(s)))));
  $("studies-empty").classList.toggle("hidden", studies.list.length > 0);
}

async function refreshStudies() {
  try {
    const data = await api("GET", "/api/studies?limit=50");
    studies.list = data.studies;
    renderStudies();
    $("studies-state").textContent = "";
  } catch (err) {
    $("studies-state").textContent = `studies unavailable: ${err.message}`;
  }
  if (studies.openId) await refreshStudy();
  scheduleStudies();
}

function scheduleStudies() {
  clearTimeout(studies.timer);
  const active = studies.list.some((s) => STUDY_ACTIVE.has(s.status));
  studies.timer = setTimeout(refreshStudies, active ? STUDY_POLL_ACTIVE_MS : STUDY_POLL_IDLE_MS);
}

// ---------------------------------------------------------------- one study

function openStudy(id) {
  if (!STUDY_ID_RE.test(id)) return;
  if (location.hash !== `#study=${id}`) { location.hash = `study=${id}`; return; }
  if (studies.openId !== id) {
    studies.openId = id;
    studies.detail = null;
    studies.table = null;
    studies.lastDone = -1;
    studies.figureKey = "";
    studies.sort = { col: "index", dir: 1 };
    $("sd-figure").removeAttribute("src");
    $("sd-head").replaceChildren();
    $("sd-body").replaceChildren();
    $("sd-msg").textContent = "";
  }
  $("study-card").classList.remove("hidden");
  renderStudies();
  refreshStudy();
}

function closeStudy() {
  studies.openId = null;
  $("study-card").classList.add("hidden");
  if (location.hash.startsWith("#study=")) history.replaceState(null, "", location.pathname);
  renderStudies();
}

function fillSelect(select, values, wanted, { optional = false } = {}) {
  const current = select.value || wanted;
  const options = (optional ? [""] : []).concat(values);
  select.replaceChildren(...options.map((v) => el("option", { value: v }, v || "—")));
  if (options.includes(current)) select.value = current;
  else if (options.includes(wanted)) select.value = wanted;
}

async function refreshStudy() {
  const id = studies.openId;
  if (!id) return;
  let detail;
  try {
    detail = await api("GET", `/api/studies/${id}?limit=1`);
  } catch (err) {
    $("sd-reason").textContent = err.status === 404 ? "this study no longer exists" : err.message;
    return;
  }
  if (studies.openId !== id) return;
  const first = studies.detail === null;
  studies.detail = detail;
  $("sd-name").textContent = detail.name;
  $("sd-id").textContent = id.slice(0, 8);
  $("sd-id").title = id;
  $("sd-status").className = `badge ${detail.status}`;
  $("sd-status").textContent = detail.status;
  $("sd-progress").textContent = progressText(detail.progress);
  $("sd-reason").textContent = detail.reason || "";
  $("sd-csv").href = `/api/studies/${id}/table?format=csv`;
  $("sd-json").href = `/api/studies/${id}/table?format=json`;
  const active = STUDY_ACTIVE.has(detail.status);
  $("sd-cancel").classList.toggle("hidden", !active);
  $("sd-resume").classList.toggle("hidden", active || detail.status === "finished" && detail.progress.done === detail.progress.total);
  $("sd-delete").classList.toggle("hidden", active);
  const swept = detail.swept.map((s) => s.path);
  if (first) {
    const metric = detail.metrics.find((m) => /^joint_ranges\.w1\.max_excursion_deg$/.test(m)) || "final_error_px";
    fillSelect($("sd-metric"), detail.metrics, metric);
    fillSelect($("sd-x"), swept, swept[0]);
    fillSelect($("sd-y"), swept, swept[1] || "", { optional: true });
    $("sd-kind").value = swept.length > 1 ? "heatmap" : "lines";
  } else {
    fillSelect($("sd-metric"), detail.metrics, $("sd-metric").value);
  }
  if (detail.progress.done !== studies.lastDone || first) {
    studies.lastDone = detail.progress.done;
    await loadStudyTable(id);
    drawStudyFigure(true);
  }
}

async function loadStudyTable(id) {
  try {
    const table = await api("GET", `/api/studies/${id}/table?format=json`);
    if (studies.openId !== id) return;
    studies.table = table;
    renderStudyTable();
  } catch (err) {
    $("sd-msg").className = "msg bad";
    $("sd-msg").textContent = `table unavailable: ${err.message}`;
  }
}

/** The table's columns to show: ids, parameters, status, the chosen and the usual metrics. */
function shownColumns() {
  const cols = studies.table.columns;
  const metric = $("sd-metric").value;
  return cols.filter((c) => c.kind === "parameter" || ["index", "repeat", "status"].includes(c.name)
    || (c.kind === "metric" && (c.name === metric || STUDY_METRIC_HINTS.some((re) => re.test(c.name)))));
}

function compareCells(a, b) {
  const na = a === null || a === undefined, nb = b === null || b === undefined;
  if (na || nb) return na === nb ? 0 : na ? 1 : -1; // empty cells last
  if (typeof a === "number" && typeof b === "number") return a - b;
  return JSON.stringify(a).localeCompare(JSON.stringify(b), undefined, { numeric: true });
}

function renderStudyTable() {
  const table = studies.table;
  if (!table) return;
  const names = table.columns.map((c) => c.name);
  const shown = shownColumns();
  const idx = shown.map((c) => names.indexOf(c.name));
  const runCol = names.indexOf("run_id");
  const sortAt = names.indexOf(studies.sort.col);
  const rows = table.rows.slice();
  if (sortAt >= 0) rows.sort((a, b) => studies.sort.dir * compareCells(a[sortAt], b[sortAt]) || a[0] - b[0]);
  $("sd-head").replaceChildren(...shown.map((c) => el("th", {
    "data-col": c.name,
    class: c.name === studies.sort.col ? (studies.sort.dir > 0 ? "asc" : "desc") : null,
    title: `sort by ${c.name}`,
    onclick: () => sortStudy(c.name),
  }, c.header)), el("th", {}, "run"));
  $("sd-body").replaceChildren(...rows.map((row) => el("tr", {},
    ...idx.map((i, k) => shown[k].name === "status"
      ? el("td", {}, el("span", { class: `badge ${row[i]}` }, row[i]))
      : el("td", { class: typeof row[i] === "number" ? "num" : null }, studyCell(row[i]))),
    el("td", {}, row[runCol] ? el("a", { href: `#run=${row[runCol]}`, class: "run-link", title: row[runCol] }, "open") : "—"))));
}

function sortStudy(col) {
  studies.sort = studies.sort.col === col ? { col, dir: -studies.sort.dir } : { col, dir: 1 };
  renderStudyTable();
}

function drawStudyFigure(force = false) {
  const id = studies.openId;
  if (!id || !studies.detail) return;
  const kind = $("sd-kind").value;
  const q = new URLSearchParams({ metric: $("sd-metric").value, x: $("sd-x").value, agg: $("sd-agg").value });
  const y = $("sd-y").value;
  if (y) q.set("y", y);
  if (kind === "heatmap" && (!y || y === q.get("x"))) {
    $("sd-fig-caption").textContent = "a heat map needs a second swept field y (choose lines for one field)";
    $("sd-figure").removeAttribute("src");
    return;
  }
  const key = `${kind}?${q}`;
  if (!force && key === studies.figureKey) return;
  studies.figureKey = key;
  q.set("t", String(studies.lastDone)); // a new image when more runs are done
  const caption = `${$("sd-metric").value} over ${q.get("x")}${y ? ` × ${y}` : ""} (${q.get("agg")} of the runs in a cell)`;
  // fetched with the token (an <img src> cannot send it: READ_TOKEN would refuse it)
  const url = `/api/studies/${id}/figures/${kind}.png?${q}`;
  fetchFigure(url).then((blobUrl) => {
    if (studies.openId !== id || studies.figureKey !== key) {
      if (blobUrl) URL.revokeObjectURL(blobUrl);
      return;
    }
    if (blobUrl) {
      showBlob($("sd-figure"), blobUrl);
      $("sd-figure").dataset.figure = url; // what the blob shows (its API address)
      $("sd-fig-caption").textContent = caption;
    } else {
      $("sd-figure").classList.add("failed");
      $("sd-fig-caption").textContent = "the figure could not be drawn (retrying at the next refresh)";
      studies.lastDone = -1;
    }
  });
}

async function studyAction(verb) {
  const id = studies.openId;
  if (!id) return;
  const msg = $("sd-msg");
  try {
    if (verb === "delete") {
      if (!window.confirm("Delete this study and all its runs?")) return;
      await api("DELETE", `/api/studies/${id}`);
      closeStudy();
    } else {
      const out = await api("POST", `/api/studies/${id}/${verb}`);
      msg.className = "msg ok";
      msg.textContent = verb === "resume" ? `resumed: ${out.n_runs} runs to go` : "cancelled";
    }
  } catch (err) {
    msg.className = "msg bad";
    msg.textContent = err.message;
  }
  await refreshStudies();
}

function studyRoute() {
  const hash = location.hash.slice(1);
  if (hash.startsWith("study=")) openStudy(decodeURIComponent(hash.slice(6)));
}

function initStudies() {
  $("study-form").addEventListener("submit", startStudy);
  $("sd-close").addEventListener("click", closeStudy);
  $("sd-cancel").addEventListener("click", () => studyAction("cancel"));
  $("sd-resume").addEventListener("click", () => studyAction("resume"));
  $("sd-delete").addEventListener("click", () => studyAction("delete"));
  for (const id of ["sd-kind", "sd-metric", "sd-x", "sd-y", "sd-agg"]) {
    $(id).addEventListener("change", () => { renderStudyTable(); drawStudyFigure(); });
  }
  window.addEventListener("hashchange", studyRoute);
  loadStudyPresets();
  refreshStudies().then(studyRoute);
}

document.addEventListener("DOMContentLoaded", initStudies);
