// PA10 servo lab dashboard: vanilla JS against the REST API (/api/...), no build step.
"use strict";

const POLL_ACTIVE_MS = 1000;   // refresh period while a run is queued or running [ms]
const POLL_IDLE_MS = 5000;     // refresh period otherwise [ms]
const FIGURE_ACTIVE_MS = 3000; // figure refresh period of a running run [ms]
const ACTIVE = new Set(["queued", "running"]);
const JOINTS = ["s1", "s2", "s3", "e1", "e2", "w1", "w2"];
const KINDS = ["joints", "error", "jacobian"];
const TOKEN_KEY = "pa10-servo-token";

const state = {
  presets: {},          // name -> {description, config}
  runs: new Map(),      // id -> run (GET /api/runs merged with GET /api/runs/{id})
  details: new Map(),   // id -> GET /api/runs/{id} (config, summary, events, live)
  order: [],            // ids, newest first
  selected: new Set(),  // ids ticked for comparison
  detailId: null,
  compareIds: null,
  pollTimer: null,
  figureTimer: null,
  lastFigureAt: 0,      // when the detail figures were last requested [ms]
  wasActive: false,     // the detail run was queued/running at the previous refresh
};

const $ = (id) => document.getElementById(id);

/** Create an element: el("td", {class: "x", title: "t"}, child, "text", ...). */
function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "dataset") Object.assign(node.dataset, value);
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  for (const child of children) {
    if (child === null || child === undefined) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

// ---------------------------------------------------------------- REST client

class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

/** Human-readable text of a FastAPI error body (422 lists name the field). */
function errorText(status, body) {
  const detail = body && body.detail !== undefined ? body.detail : body;
  if (Array.isArray(detail)) {
    return detail.map((d) => {
      const loc = (d.loc || []).filter((p) => p !== "body").join(".");
      return loc ? `${loc}: ${d.msg}` : d.msg;
    }).join("; ");
  }
  if (detail && typeof detail === "object") return detail.message || JSON.stringify(detail);
  return detail ? String(detail) : `HTTP ${status}`;
}

async function api(method, path, body) {
  const headers = { Accept: "application/json" };
  const token = localStorage.getItem(TOKEN_KEY);
  if (token) headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const resp = await fetch(path, {
    method, headers, body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await resp.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!resp.ok) {
    if (resp.status === 401 || resp.status === 403) askToken();
    throw new ApiError(resp.status, errorText(resp.status, data));
  }
  return data;
}

function askToken() {
  const current = localStorage.getItem(TOKEN_KEY) || "";
  const value = window.prompt("API token of this server (PA10_SERVO_TOKEN); empty to clear:", current);
  if (value === null) return;
  if (value.trim()) localStorage.setItem(TOKEN_KEY, value.trim());
  else localStorage.removeItem(TOKEN_KEY);
}

// ---------------------------------------------------------------- formatting

function num(x, digits = 3) {
  if (x === null || x === undefined || Number.isNaN(Number(x))) return "—";
  const v = Number(x);
  if (v === 0) return "0";
  if (Math.abs(v) >= 1e4 || Math.abs(v) < 1e-3) return v.toExponential(2);
  return String(Number(v.toPrecision(digits)));
}

function fmtAlpha(cfg) {
  const a = (cfg && cfg.alpha) || [];
  return a.length ? `(${a.map((v) => num(v)).join(", ")})` : "—";
}

function fmtJ0(cfg) {
  const j0 = cfg && cfg.J0;
  if (!Array.isArray(j0)) return "—";
  return j0.map((row) => `[${row.map((v) => num(v)).join(", ")}]`).join(" ");
}

function fmtShare(summary) {
  const share = summary && summary.motion_share;
  if (!share) return "—";
  return Object.entries(share)
    .map(([name, v]) => `${name.toUpperCase()} ${Math.round(100 * v)}`)
    .join(" · ");
}

function w1Interval(run) {
  const s = run.summary && run.summary.joint_ranges && run.summary.joint_ranges.w1;
  if (s) {
    const text = `${num(s.min_reached_deg, 4)}–${num(s.max_reached_deg, 4)}`;
    const range = s.range_deg ? ` [${num(s.range_deg[0])}–${num(s.range_deg[1])}]` : "";
    return { text: text + range, bad: s.samples_outside > 0, title: `${s.samples_outside} samples outside the range, largest excursion ${num(s.max_excursion_deg)} deg` };
  }
  const range = run.config && run.config.joint_ranges_deg && run.config.joint_ranges_deg.w1;
  return { text: range ? `— [${num(range[0])}–${num(range[1])}]` : "—", bad: false, title: "" };
}

function fmtTime(iso) {
  if (!iso) return "—";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  const today = new Date().toDateString() === d.toDateString();
  return today ? d.toLocaleTimeString() : d.toLocaleString();
}

/** Simulated time so far and duration [s] of a run. */
function progressOf(run) {
  const cfg = run.config || {};
  const period = Number(cfg.control_period_s) || 0.034;
  const duration = Number(cfg.duration_s) || 0;
  let n = run.n_samples;
  if (n === undefined && run.progress && typeof run.progress === "object") n = run.progress.k;
  let done = n !== undefined && n !== null ? n * period : null;
  if (run.live && run.live.t_s !== null && run.live.t_s !== undefined) {
    done = Math.max(done || 0, run.live.t_s + period);
  }
  if (run.summary && run.summary.sim_time_s !== undefined) done = run.summary.sim_time_s;
  if (typeof run.progress === "number" && done === null) done = run.progress * duration;
  return { done: done === null ? null : Math.min(done, duration || done), duration };
}

function shortId(id) { return id.slice(0, 8); }

function exportLinks(id) {
  return el("span", { class: "exports" }, ...["csv", "json", "npz"].map((fmt) =>
    el("a", {
      href: `/api/runs/${encodeURIComponent(id)}/export?format=${fmt}`,
      download: "", class: `export export-${fmt}`, title: `Download the samples as ${fmt.toUpperCase()}`,
    }, fmt.toUpperCase())));
}

// ---------------------------------------------------------------- health, presets

async function loadHealth() {
  const box = $("health");
  try {
    const h = await api("GET", "/api/health");
    box.textContent = `server: ${h.status || "ok"}${h.version ? ` · v${h.version}` : ""}`;
    box.className = "health ok";
    setLiveLink(h);
  } catch (err) {
    box.textContent = `server: unreachable (${err.message})`;
    box.className = "health bad";
    setLiveLink({});
  }
}

/** The viser live view: a URL field of /api/health if there is one, else same host, port 8080. */
function setLiveLink(h) {
  const link = $("live-link");
  const view = (h && typeof h.view === "object" && h.view) || {};
  let url = h.view_url || h.live_view_url || h.viser_url || view.url || null;
  const port = h.view_port || view.port || 8080;
  const flag = typeof h.view === "boolean" ? h.view : (h.view_enabled ?? view.enabled ?? true);
  if (!url) url = `${location.protocol}//${location.hostname}:${port}/`;
  link.href = url;
  link.title = flag ? `viser live view at ${url}` : "the live view is not running on this server";
  link.classList.toggle("disabled", !flag);
  link.textContent = flag ? "Live 3-D view ↗" : "Live 3-D view (off) ↗";
  $("token-button").classList.toggle("hidden", !h.auth_required && !localStorage.getItem(TOKEN_KEY));
}

async function loadPresets() {
  const data = await api("GET", "/api/presets");
  const list = Array.isArray(data) ? data : (data.presets || Object.entries(data).map(([name, p]) => ({ name, ...p })));
  const select = $("f-preset");
  select.replaceChildren();
  for (const p of list) {
    state.presets[p.name] = p;
    select.append(el("option", { value: p.name }, p.name));
  }
  if (state.presets.case3) select.value = "case3";
  fillForm();
}

function fillForm() {
  const p = state.presets[$("f-preset").value];
  if (!p) return;
  const cfg = p.config || {};
  $("preset-desc").textContent = p.description || "";
  $("f-gain").value = cfg.gain;
  const alpha = cfg.alpha || [0, 0, 0];
  $("f-a1").value = alpha[0]; $("f-a2").value = alpha[1]; $("f-a3").value = alpha[2];
  $("f-source").value = cfg.feature_source || "vision";
  $("f-pace").value = "realtime";
  $("f-duration").value = cfg.duration_s;
}

async function startRun(event) {
  event.preventDefault();
  const msg = $("start-msg");
  const button = $("start-button");
  const overrides = {
    gain: Number($("f-gain").value),
    alpha: [Number($("f-a1").value), Number($("f-a2").value), Number($("f-a3").value)],
    feature_source: $("f-source").value,
    pace: $("f-pace").value,
    duration_s: Number($("f-duration").value),
  };
  button.disabled = true;
  msg.className = "msg";
  msg.textContent = "starting…";
  try {
    const run = await api("POST", "/api/runs", { preset: $("f-preset").value, overrides });
    msg.textContent = `started run ${shortId(run.id)} (${run.status})`;
    msg.dataset.runId = run.id;
    msg.className = "msg ok";
    await refreshRuns();
  } catch (err) {
    msg.textContent = err.status === 429 ? `queue full: ${err.message}` : `not started: ${err.message}`;
    msg.className = "msg bad";
  } finally {
    button.disabled = false;
  }
}

// ---------------------------------------------------------------- runs table

async function refreshRuns() {
  const status = $("status-filter").value;
  try {
    const data = await api("GET", `/api/runs${status ? `?status=${encodeURIComponent(status)}` : ""}`);
    const list = Array.isArray(data) ? data : (data.runs || data.items || []);
    await hydrate(list, !status);
    state.runs = new Map(list.map((r) => [r.id, { ...(state.details.get(r.id) || {}), ...r }]));
    state.order = list.map((r) => r.id);
    renderRuns();
    $("refresh-state").textContent = `updated ${new Date().toLocaleTimeString()}`;
  } catch (err) {
    $("refresh-state").textContent = `refresh failed: ${err.message}`;
  }
  if (state.detailId) await refreshDetail();
  schedulePoll();
}

/**
 * Fetch GET /api/runs/{id} for list entries that lack their config/summary: new runs,
 * runs whose status changed, and active runs (progress); ended runs are fetched once.
 */
async function hydrate(list, prune) {
  const need = list.filter((r) => {
    if (r.config && r.summary !== undefined) return false;
    const d = state.details.get(r.id);
    return !d || d.status !== r.status || ACTIVE.has(r.status);
  });
  const queue = [...need];
  const worker = async () => {
    for (let r = queue.shift(); r; r = queue.shift()) {
      try { state.details.set(r.id, await api("GET", `/api/runs/${encodeURIComponent(r.id)}`)); } catch { /* shown next time */ }
    }
  };
  await Promise.all(Array.from({ length: Math.min(6, queue.length) }, worker));
  if (prune) {
    const ids = new Set(list.map((r) => r.id));
    for (const id of [...state.details.keys()]) if (!ids.has(id)) state.details.delete(id);
  }
}

function anyActive() {
  for (const r of state.runs.values()) if (ACTIVE.has(r.status)) return true;
  return false;
}

function schedulePoll() {
  clearTimeout(state.pollTimer);
  state.pollTimer = setTimeout(refreshRuns, anyActive() ? POLL_ACTIVE_MS : POLL_IDLE_MS);
}

function renderRuns() {
  const body = $("runs-body");
  const existing = new Map([...body.children].map((tr) => [tr.dataset.runId, tr]));
  const rows = state.order.map((id) => {
    const run = state.runs.get(id);
    const tr = existing.get(id) || el("tr", { dataset: { runId: id } });
    fillRow(tr, run);
    return tr;
  });
  body.replaceChildren(...rows);
  $("runs-empty").classList.toggle("hidden", rows.length > 0);
  for (const id of [...state.selected]) if (!state.runs.has(id)) state.selected.delete(id);
  updateCompareButton();
}

function fillRow(tr, run) {
  const cfg = run.config || {};
  const s = run.summary || {};
  const active = ACTIVE.has(run.status);
  const prog = progressOf(run);
  const w1 = w1Interval(run);
  const pct = prog.duration && prog.done !== null ? Math.min(100, (100 * prog.done) / prog.duration) : 0;
  const progress = el("div", { class: "progress", title: `${num(pct, 3)} %` },
    el("div", { class: "bar", style: `width:${pct.toFixed(1)}%` }),
    el("span", {}, `${prog.done === null ? "—" : prog.done.toFixed(1)} / ${num(prog.duration)}`));
  const check = el("input", {
    type: "checkbox", class: "select", "aria-label": `select run ${shortId(run.id)} for comparison`,
    onchange: (e) => {
      if (e.target.checked) state.selected.add(run.id); else state.selected.delete(run.id);
      updateCompareButton();
    },
  });
  check.checked = state.selected.has(run.id);
  const actions = el("span", { class: "actions" },
    el("button", { type: "button", class: "button small", onclick: () => openDetail(run.id) }, "Details"),
    active
      ? el("button", { type: "button", class: "button small danger stop", onclick: () => stopRun(run.id) }, "Stop")
      : el("button", { type: "button", class: "button small delete", onclick: () => deleteRun(run.id) }, "Delete"));
  const cells = [
    el("td", {}, check),
    el("td", {}, el("a", { href: `#run=${run.id}`, class: "run-id", title: run.id }, el("code", {}, shortId(run.id)))),
    el("td", {}, run.preset || "custom"),
    el("td", {}, el("span", { class: `badge ${run.status}`, title: run.reason || "" }, run.status)),
    el("td", { class: "nowrap" }, fmtTime(run.created_at)),
    el("td", { class: "progress-cell" }, progress),
    el("td", { class: "nowrap" }, fmtAlpha(cfg)),
    el("td", { class: "num" }, num(cfg.gain)),
    el("td", { class: "nowrap" }, fmtJ0(cfg)),
    el("td", { class: "num" }, active ? "…" : num(s.final_error_px)),
    el("td", { class: "num" }, active ? "…" : (s.settle_time_s === null ? "not settled" : num(s.settle_time_s))),
    el("td", { class: "nowrap" }, active ? "…" : fmtShare(s)),
    el("td", { class: `nowrap${w1.bad ? " outside" : ""}`, title: w1.title }, active ? "…" : w1.text),
    el("td", {}, run.n_samples > 0 || (run.n_samples === undefined && !ACTIVE.has(run.status)) ? exportLinks(run.id) : "—"),
    el("td", {}, actions),
  ];
  tr.className = `status-${run.status}${state.detailId === run.id ? " current" : ""}`;
  tr.replaceChildren(...cells);
}

function updateCompareButton() {
  const n = state.selected.size;
  const button = $("compare-button");
  button.textContent = `Compare selected (${n})`;
  button.disabled = n < 2 || n > 8;
  button.title = n > 8 ? "at most 8 runs" : "tick two or more runs";
}

async function stopRun(id) {
  try { await api("POST", `/api/runs/${encodeURIComponent(id)}/stop`); } catch (err) { alert(`stop failed: ${err.message}`); }
  await refreshRuns();
}

async function deleteRun(id) {
  if (!confirm(`Delete run ${shortId(id)} with all its samples and events?`)) return;
  try {
    await api("DELETE", `/api/runs/${encodeURIComponent(id)}`);
    state.selected.delete(id);
    if (state.detailId === id) closeDetail();
  } catch (err) { alert(`delete failed: ${err.message}`); }
  await refreshRuns();
}

// ---------------------------------------------------------------- detail

/** Swap an <img> to a new URL only once the new image has loaded (no flicker). */
function loadImage(img, url, onDone) {
  const next = new Image();
  next.onload = () => {
    img.src = next.src;
    img.classList.remove("failed");
    if (onDone) onDone(true);
  };
  next.onerror = () => { img.classList.add("failed"); if (onDone) onDone(false); };
  next.src = url;
}

function figureUrl(id, kind) {
  return `/api/runs/${encodeURIComponent(id)}/figures/${kind}.png?width_px=800&height_px=440&t=${Date.now()}`;
}

function openDetail(id) {
  if (location.hash !== `#run=${id}`) { location.hash = `run=${id}`; return; }
  state.detailId = id;
  state.compareIds = null;
  $("compare-card").classList.add("hidden");
  $("detail-card").classList.remove("hidden");
  for (const kind of KINDS) $(`d-fig-${kind}`).removeAttribute("src");
  state.lastFigureAt = 0;
  state.wasActive = false;
  $("d-camera").removeAttribute("src");
  refreshDetail();
  renderRuns();
  $("detail-card").scrollIntoView({ behavior: "smooth", block: "start" });
}

function closeDetail() {
  state.detailId = null;
  $("detail-card").classList.add("hidden");
  if (location.hash.startsWith("#run=")) history.replaceState(null, "", location.pathname);
  renderRuns();
}

function kv(dl, pairs) {
  dl.replaceChildren(...pairs.flatMap(([k, v]) => [el("dt", {}, k), el("dd", {}, v)]));
}

async function refreshDetail() {
  const id = state.detailId;
  let run;
  try { run = await api("GET", `/api/runs/${encodeURIComponent(id)}`); } catch (err) {
    $("d-reason").textContent = err.status === 404 ? "this run no longer exists" : err.message;
    return;
  }
  if (id !== state.detailId) return;
  state.details.set(run.id, run);
  const cfg = run.config || {};
  const s = run.summary || {};
  const active = ACTIVE.has(run.status);
  $("d-id").textContent = shortId(run.id);
  $("d-id").title = run.id;
  $("d-status").textContent = run.status;
  $("d-status").className = `badge ${run.status}`;
  $("d-reason").textContent = [
    run.preset ? `preset ${run.preset}` : "custom config",
    `created ${fmtTime(run.created_at)}`,
    run.started_at ? `started ${fmtTime(run.started_at)}` : null,
    run.ended_at ? `ended ${fmtTime(run.ended_at)}` : null,
    run.reason ? `reason: ${run.reason}` : null,
  ].filter(Boolean).join(" · ");
  $("d-exports").replaceChildren(exportLinks(run.id));
  $("d-stop").classList.toggle("hidden", !active);
  $("d-stop").onclick = () => stopRun(run.id);
  const ranges = Object.entries(cfg.joint_ranges_deg || {})
    .map(([j, [lo, hi]]) => `${j.toUpperCase()} ${num(lo)}–${num(hi)}`).join(", ") || "none";
  kv($("d-config"), [
    ["active joints", (cfg.active_joints || []).map((j) => JOINTS[j - 1].toUpperCase()).join(", ")],
    ["features", (cfg.features || []).join(", ") + " [px]"],
    ["α = (α1, α2, α3)", `${fmtAlpha(cfg)} [-, deg², -]`],
    ["gain K [-]", num(cfg.gain)],
    ["Ĵ(0) [px/deg]", fmtJ0(cfg)],
    ["ρ [deg²]", num(cfg.rho)],
    ["Φ2 ranges [deg]", ranges],
    ["feature source", cfg.feature_source],
    ["pace", cfg.pace],
    ["duration [s]", num(cfg.duration_s)],
    ["period T [s]", num(cfg.control_period_s)],
  ]);
  const w1 = w1Interval(run);
  const prog = progressOf(run);
  kv($("d-summary"), [
    ["simulated [s]", prog.done === null ? "—" : `${prog.done.toFixed(2)} of ${num(prog.duration)}`],
    ["final |e| [px]", num(s.final_error_px)],
    ["settle time [s]", s.settle_time_s === null ? "not settled" : num(s.settle_time_s)],
    ["motion share [%]", fmtShare(s)],
    ["total motion [deg]", s.total_motion_deg ? Object.entries(s.total_motion_deg).map(([k, v]) => `${k.toUpperCase()} ${num(v)}`).join(" · ") : "—"],
    ["W1 interval [deg]", w1.text],
    ["samples outside W1 range", s.joint_ranges && s.joint_ranges.w1 ? String(s.joint_ranges.w1.samples_outside) : "—"],
    ["RMS tracking error [px]", num(s.rms_track_err_px)],
    ["real-time factor [-]", num(s.realtime_factor)],
  ]);
  const events = run.events || [];
  $("d-events").replaceChildren(...(events.length ? events.map((e) => el("tr", {},
    el("td", { class: "num" }, e.t_s === null || e.t_s === undefined ? "—" : num(e.t_s, 4)),
    el("td", {}, e.kind),
    el("td", {}, el("code", {}, JSON.stringify(e.payload || {}))))) : [el("tr", {}, el("td", { colspan: 3, class: "hint" }, "no events"))]));
  const now = Date.now();
  const ended = state.wasActive && !active;  // reload once more with the final samples
  const elapsed = now - state.lastFigureAt >= FIGURE_ACTIVE_MS;
  if (!$("d-fig-joints").getAttribute("src") || ended || (active && elapsed)) {
    state.lastFigureAt = now;
    for (const kind of KINDS) loadImage($(`d-fig-${kind}`), figureUrl(run.id, kind));
  }
  state.wasActive = active;
  // the hand image exists while a 'vision' run runs ('projection' renders none)
  const camera = run.status === "running" && cfg.feature_source !== "projection";
  if (camera) {
    loadImage($("d-camera"), `/api/runs/${encodeURIComponent(run.id)}/camera.png?t=${now}`,
      (ok) => { if (state.detailId === run.id) $("d-camera-box").classList.toggle("hidden", !ok); });
  } else {
    $("d-camera-box").classList.add("hidden");
  }
}

// ---------------------------------------------------------------- comparison

function openCompare(ids) {
  const hash = `#compare=${ids.join(",")}`;
  if (location.hash !== hash) { location.hash = hash.slice(1); return; }
  state.compareIds = ids;
  $("detail-card").classList.add("hidden");
  state.detailId = null;
  $("compare-card").classList.remove("hidden");
  $("c-count").textContent = String(ids.length);
  $("c-runs").textContent = ids.map((id) => {
    const r = state.runs.get(id);
    return r ? `${shortId(id)} ${r.preset || "custom"} α=${fmtAlpha(r.config)} K=${num(r.config.gain)} (${r.status})` : shortId(id);
  }).join(" | ");
  const q = encodeURIComponent(ids.join(","));
  for (const kind of KINDS) {
    const img = $(`c-fig-${kind}`);
    img.removeAttribute("src");
    loadImage(img, `/api/compare.png?ids=${q}&kind=${kind}&width_px=800&height_px=440&t=${Date.now()}`);
  }
  $("compare-card").scrollIntoView({ behavior: "smooth", block: "start" });
}

function closeCompare() {
  state.compareIds = null;
  $("compare-card").classList.add("hidden");
  if (location.hash.startsWith("#compare=")) history.replaceState(null, "", location.pathname);
}

function route() {
  const hash = location.hash.slice(1);
  if (hash.startsWith("run=")) openDetail(decodeURIComponent(hash.slice(4)));
  else if (hash.startsWith("compare=")) openCompare(decodeURIComponent(hash.slice(8)).split(",").filter(Boolean));
}

// ---------------------------------------------------------------- wiring

function init() {
  $("start-form").addEventListener("submit", startRun);
  $("f-preset").addEventListener("change", fillForm);
  $("status-filter").addEventListener("change", refreshRuns);
  $("compare-button").addEventListener("click", () => {
    const ids = state.order.filter((id) => state.selected.has(id)).reverse(); // oldest first
    openCompare(ids);
  });
  $("d-close").addEventListener("click", closeDetail);
  $("c-close").addEventListener("click", closeCompare);
  $("token-button").addEventListener("click", askToken);
  window.addEventListener("hashchange", route);
  loadHealth();
  setInterval(loadHealth, 15000);
  loadPresets().catch((err) => {
    $("start-msg").textContent = `presets unavailable: ${err.message}`;
    $("start-msg").className = "msg bad";
  });
  refreshRuns().then(route);
}

document.addEventListener("DOMContentLoaded", init);
