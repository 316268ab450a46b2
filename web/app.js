// PA10 servo lab dashboard: vanilla JS against the REST API (/api/...), no build step.
"use strict";

const POLL_ACTIVE_MS = 1000;   // refresh period while a run is queued or running [ms]
const POLL_IDLE_MS = 5000;     // refresh period otherwise [ms]
const FIGURE_ACTIVE_MS = 3000; // shortest figure refresh period of a running run [ms]
const FIGURE_IDLE_SHARE = 2;   // a running run's figures wait this many times their last draw [-]
const COPIED_MS = 1500;        // how long a copy button says "copied" [ms]
// run statuses: the server's RunStatus enum, read from GET /api/health (statuses.all/active)
// before the first refresh; the dashboard keeps no list of its own
const STATUSES = { all: [], active: new Set() };
const ACTIVE = STATUSES.active;
const RUN_ID_RE = /^[0-9a-f]{32}$/; // run ids: a uuid4 as 32 lowercase hex digits
const JOINTS = ["s1", "s2", "s3", "e1", "e2", "w1", "w2"];
const KINDS = ["joints", "error", "jacobian", "effort"]; // the server's figure kinds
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
  detailMissing: false, // the detail id names no run (bad or unknown id)
  figureId: null,       // run whose figures the detail shows
  figureBusy: false,    // a batch of detail figures is loading
  figureAgain: false,   // load another batch once the current one is in
  lastFigureAt: 0,      // when the detail figures were last requested [ms]
  figureCostMs: 0,      // how long the last batch of detail figures took [ms]
  wasActive: false,     // the detail run was queued/running at the previous refresh
  copied: { id: null, until: 0 }, // run id copied last, for the button's feedback
  form: { ui: null, loaded: false }, // the start form (web/form.js), built from the API's schema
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
  constructor(status, message, detail = null) { super(message); this.status = status; this.detail = detail; }
}

const LOC_CONTAINERS = new Set(["body", "overrides", "config", "query", "path"]);

/** The field a 422 entry's loc names, in words: ["body", "overrides", "alpha", 2] -> "α3". */
function fieldName(loc) {
  const parts = (loc || []).filter((p) => !LOC_CONTAINERS.has(p));
  if (parts[0] === "alpha" && Number.isInteger(parts[1])) return [`α${parts[1] + 1}`, ...parts.slice(2)].join(".");
  if (parts[0] === "run_id") return "run id";
  return parts.join(".");
}

/** pydantic's message in short words: "Input should be greater than 0" -> "must be > 0". */
function humanMessage(msg, field) {
  let m = String(msg || "").replace(/^Value error, /, "");
  if (field && m.startsWith(`${field}: `)) m = m.slice(field.length + 2);
  const rules = [
    [/^Input should be greater than or equal to (.+)$/, "must be ≥ $1"],
    [/^Input should be greater than (.+)$/, "must be > $1"],
    [/^Input should be less than or equal to (.+)$/, "must be ≤ $1"],
    [/^Input should be less than (.+)$/, "must be < $1"],
    [/^Input should be a finite number$/, "must be a finite number"],
    [/^Input should be a valid (number|integer).*$/, "must be a $1"],
    [/^String should match pattern .*$/, "has the wrong format"],
    [/^Input should be (.+)$/, "must be $1"],
    [/^Field required$/, "is required"],
    [/^Extra inputs are not permitted$/, "is not a known setting"],
  ];
  for (const [re, out] of rules) if (re.test(m)) return m.replace(re, out);
  return m;
}

/** Human-readable text of a FastAPI error body (422 lists name the field). */
function errorText(status, body) {
  const detail = body && body.detail !== undefined ? body.detail : body;
  if (Array.isArray(detail)) {
    return detail.map((d) => {
      const field = fieldName(d.loc);
      const msg = humanMessage(d.msg, field);
      return field ? `${field}: ${msg}` : msg;
    }).join("; ");
  }
  if (detail && typeof detail === "object") return detail.message || JSON.stringify(detail);
  return detail ? String(detail) : `HTTP ${status}`;
}

async function api(method, path, body) {
  const headers = { Accept: "application/json", ...authHeaders() };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const resp = await fetch(path, {
    method, headers, body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await resp.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!resp.ok) {
    if (resp.status === 401 || resp.status === 403) askToken();
    throw new ApiError(resp.status, errorText(resp.status, data), data && data.detail !== undefined ? data.detail : null);
  }
  return data;
}

/** The Authorization header of the stored token ({} without one). */
function authHeaders() {
  const token = localStorage.getItem(TOKEN_KEY);
  return token ? { Authorization: `Bearer ${token}` } : {};
}

/**
 * Downloads (<a download href="/api/...">) with a token: a link cannot send the header
 * (a server with READ_TOKEN refuses it), so the file is fetched with it and saved from a
 * blob URL under the server's file name. Without a token the link works as it is.
 */
async function authDownload(event) {
  const a = event.target instanceof Element ? event.target.closest("a[download]") : null;
  if (!a || !localStorage.getItem(TOKEN_KEY)) return;
  const url = new URL(a.href, location.href);
  if (url.origin !== location.origin || !url.pathname.startsWith("/api/")) return;
  event.preventDefault();
  let resp;
  try { resp = await fetch(url, { headers: authHeaders() }); } catch (err) { alert(`download failed: ${err.message}`); return; }
  if (!resp.ok) {
    if (resp.status === 401 || resp.status === 403) askToken();
    alert(`download failed: HTTP ${resp.status}`);
    return;
  }
  const match = /filename\*?=(?:UTF-8'')?"?([^";]+)"?/i.exec(resp.headers.get("Content-Disposition") || "");
  const name = match ? decodeURIComponent(match[1]) : (a.getAttribute("download") || url.pathname.split("/").pop());
  const blobUrl = URL.createObjectURL(await resp.blob());
  const save = el("a", { href: blobUrl, download: name, class: "hidden" });
  document.body.append(save);
  save.click();
  save.remove();
  setTimeout(() => URL.revokeObjectURL(blobUrl), 60_000);
}

function askToken() {
  const current = localStorage.getItem(TOKEN_KEY) || "";
  const value = window.prompt("API token of this server (PA10_SERVO_TOKEN); empty to clear:", current);
  if (value === null) return;
  if (value.trim()) localStorage.setItem(TOKEN_KEY, value.trim());
  else localStorage.removeItem(TOKEN_KEY);
}

// ---------------------------------------------------------------- formatting

/** A setting or count: up to `digits` significant digits, trailing zeros dropped (0.05, 2e-5). */
function num(x, digits = 3) {
  if (x === null || x === undefined || Number.isNaN(Number(x))) return "—";
  const v = Number(x);
  if (v === 0) return "0";
  if (Math.abs(v) >= 1e4 || Math.abs(v) < 1e-3) return v.toExponential(2).replace(/\.?0+e/, "e").replace("e+", "e");
  return String(Number(v.toPrecision(digits)));
}

/**
 * A measured value (final |e|, RMS, factors): always 3 significant digits, in one
 * notation per magnitude: exponent below 0.01 (7.31e-4, 1.45e-3), plain from there (0.0512, 2.00, 123).
 */
function sig3(x) {
  if (x === null || x === undefined || !Number.isFinite(Number(x))) return "—";
  const v = Number(x);
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a < 1e-2 || a >= 1e6) return v.toExponential(2).replace("e+", "e");
  if (a >= 1e3) return String(Math.round(v));
  return v.toPrecision(3);
}

function fmtAlpha(cfg) {
  const a = (cfg && cfg.alpha) || [];
  return a.length ? `(${a.map((v) => num(v)).join(", ")})` : "—";
}

/**
 * Current α and K of a run and their live changes. Applied changes come from the
 * 'set' events (with the simulated time they took effect); while the run runs,
 * live.config also holds changes accepted but not yet applied (t_s null: pending).
 * Returns {alpha, gain, changes: [{name: "α3" | "K", from, to, t_s}]}.
 */
function currentParams(run) {
  const cfg = run.config || {};
  let alpha = [...(cfg.alpha || [])];
  let gain = cfg.gain;
  const changes = [];
  const diff = (newAlpha, newGain, t_s) => {
    if (Array.isArray(newAlpha)) {
      newAlpha.forEach((v, i) => {
        if (Number(v) !== Number(alpha[i])) changes.push({ name: `α${i + 1}`, from: alpha[i], to: v, t_s });
      });
      alpha = [...newAlpha];
    }
    if (newGain !== undefined && newGain !== null) {
      if (Number(newGain) !== Number(gain)) changes.push({ name: "K", from: gain, to: newGain, t_s });
      gain = newGain;
    }
  };
  for (const e of run.events || []) {
    if (e.kind === "set" && e.payload) diff(e.payload.alpha, e.payload.gain, e.t_s ?? null);
  }
  const live = run.live && run.live.config;
  if (live && ACTIVE.has(run.status)) diff(live.alpha, live.gain, null);
  return { alpha, gain, changes };
}

function fmtChange(c) {
  const when = c.t_s === null || c.t_s === undefined ? "(pending)" : `at ${Number(c.t_s).toFixed(1)} s`;
  return `${c.name} ${num(c.from)}→${num(c.to)} ${when}`;
}

/** A note under a changed value: the last change, "+n" more; the tooltip lists all. */
function changeNote(changes, started) {
  if (!changes.length) return null;
  const last = changes[changes.length - 1];
  const more = changes.length > 1 ? ` (+${changes.length - 1})` : "";
  const title = `Changed live during the run (started with ${started}):\n${changes.map(fmtChange).join("\n")}`;
  return el("span", { class: "changed", title }, fmtChange(last) + more);
}

// ---------------------------------------------------------------- control methods

/** Name -> {title, reference, oracle, uses_alpha, settings} from GET /api/methods. */
const METHODS = new Map();
const DEFAULT_METHOD = "adaptive_wpinv"; // RunConfig's default: runs stored before it have none

async function loadMethods() {
  try {
    const list = await api("GET", "/api/methods");
    for (const m of list) METHODS.set(m.name, m);
  } catch { /* the names alone still show */ }
}

function methodOf(cfg) {
  return (cfg && cfg.method) || DEFAULT_METHOD;
}

/** True when (α1, α2, α3) mean something to the run's method (the paper's). */
function usesAlpha(cfg) {
  const m = METHODS.get(methodOf(cfg));
  return m ? m.uses_alpha : methodOf(cfg) === DEFAULT_METHOD;
}

/** The run's control method, e.g. "adaptive_wln + FF", the oracle marked. */
function fmtMethod(cfg) {
  const name = methodOf(cfg);
  const m = METHODS.get(name);
  const oracle = m ? m.oracle : name === "calibrated_ibvs";
  const title = m ? `${m.title}; ${m.reference}` : name;
  const parts = String(name).split("_"); // a long name may break after an underscore (<wbr>)
  const words = parts.flatMap((part, i) => (i < parts.length - 1 ? [`${part}_`, el("wbr")] : [part]));
  return el("span", { class: `method${oracle ? " oracle" : ""}`, title },
    ...words, oracle ? " (oracle)" : null, cfg && cfg.feedforward ? " + FF" : null);
}

function fmtJ0(cfg) {
  const j0 = cfg && cfg.J0;
  if (!Array.isArray(j0)) return cfg && cfg.J0_init && cfg.J0_init.kind === "explore" ? "measured at t = 0" : "—";
  // no break inside a row (non-breaking spaces): a narrow cell wraps between rows only
  return j0.map((row) => `[${row.map((v) => num(v)).join(",\u00a0")}]`).join(" ");
}

function fmtShare(summary) {
  const share = summary && summary.motion_share;
  if (!share) return "—";
  return Object.entries(share) // null: nothing moved, the share is undefined
    .map(([name, v]) => `${name.toUpperCase()}\u00a0${v === null || v === undefined ? "—" : Math.round(100 * v)}`)
    .join("\u00a0· "); // a narrow cell wraps between joints only
}

/**
 * The runs table's range cell: with W1 the only ranged joint (the paper's cases) the
 * interval it reached and its range; with several ranged joints the largest excursion
 * beyond a range and whose it is ("all inside" when none left its range).
 */
function rangeCell(run) {
  const uses = (run.summary && run.summary.joint_ranges) || {};
  const names = Object.keys(uses);
  const configured = Object.keys((run.config && run.config.joint_ranges_deg) || {});
  const onlyW1 = (list) => list.length === 1 && list[0] === "w1";
  if (onlyW1(names) || (!names.length && onlyW1(configured))) {
    const s = uses.w1;
    if (s) {
      const text = `W1\u00a0${num(s.min_reached_deg, 4)}–${num(s.max_reached_deg, 4)}`;
      const range = s.range_deg ? ` [${num(s.range_deg[0])}–${num(s.range_deg[1])}]` : "";
      return { text: text + range, bad: s.samples_outside > 0, title: `${s.samples_outside} samples outside the range, largest excursion ${num(s.max_excursion_deg)} deg` };
    }
    const range = run.config.joint_ranges_deg.w1;
    return { text: `W1 — [${num(range[0])}–${num(range[1])}]`, bad: false, title: "" };
  }
  if (!names.length) return { text: configured.length ? "…" : "no ranges", bad: false, title: "" };
  const worst = worstExcursion(uses);
  const title = names.map((n) => `${n.toUpperCase()}: reached ${num(uses[n].min_reached_deg, 4)}–${num(uses[n].max_reached_deg, 4)} of ${num(uses[n].range_deg[0])}–${num(uses[n].range_deg[1])}, ${uses[n].samples_outside} samples outside`).join("\n");
  if (!worst || worst.excursion <= 0) return { text: `all ${names.length} inside`, bad: false, title };
  return { text: `${worst.joint.toUpperCase()} ${num(worst.excursion)} beyond`, bad: true, title };
}

/** The joint that went furthest beyond its range: {joint, excursion [deg], use}, or null. */
function worstExcursion(uses) {
  let worst = null;
  for (const [joint, use] of Object.entries(uses || {})) {
    const x = Number(use.max_excursion_deg);
    if (Number.isFinite(x) && (!worst || x > worst.excursion)) worst = { joint, excursion: x, use };
  }
  return worst;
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

/** Put `text` on the clipboard (the async API needs a secure context: else execCommand, else a prompt). */
async function copyText(text) {
  try {
    if (navigator.clipboard && window.isSecureContext) {
      await navigator.clipboard.writeText(text);
      return true;
    }
  } catch { /* fall back below */ }
  const area = el("textarea", { readonly: true, style: "position:fixed;top:0;left:0;opacity:0" });
  area.value = text;
  document.body.append(area);
  area.select();
  let ok = false;
  try { ok = document.execCommand("copy"); } catch { ok = false; }
  area.remove();
  if (!ok) window.prompt("Copy the run id:", text);
  return ok;
}

/** A small button copying the full run id; it says "copied" for a moment after a click. */
function copyButton(id) {
  const copied = state.copied.id === id && Date.now() < state.copied.until;
  return el("button", {
    type: "button", class: `copy-id${copied ? " copied" : ""}`, dataset: { runId: id },
    title: `Copy the full run id ${id}`, "aria-label": `copy the full run id ${id}`,
    onclick: async (e) => {
      const button = e.currentTarget;
      if (await copyText(id)) {
        state.copied = { id, until: Date.now() + COPIED_MS };
        button.textContent = "copied";
        button.classList.add("copied");
        setTimeout(() => { button.textContent = "copy"; button.classList.remove("copied"); }, COPIED_MS);
      }
    },
  }, copied ? "copied" : "copy");
}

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
    setStatuses(h.statuses);
  } catch (err) {
    box.textContent = `server: unreachable (${err.message})`;
    box.className = "health bad";
    setLiveLink({});
  }
}

/** Take the run statuses from the server (GET /api/health) and list them in the filter. */
function setStatuses(statuses) {
  if (!statuses || !Array.isArray(statuses.all)) return;
  if (STATUSES.all.join() === statuses.all.join()) return;
  STATUSES.all = statuses.all.slice();
  ACTIVE.clear();
  for (const s of statuses.active || []) ACTIVE.add(s);
  const select = $("status-filter");
  const chosen = select.value;
  select.replaceChildren(el("option", { value: "" }, "all"), ...STATUSES.all.map((s) => el("option", { value: s }, s)));
  select.value = STATUSES.all.includes(chosen) ? chosen : "";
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

const CUSTOM = ""; // the preset menu's entry for settings that came from a run, not a preset

async function loadPresets(select = null) {
  const data = await api("GET", "/api/presets");
  const list = Array.isArray(data) ? data : (data.presets || []);
  state.presets = {};
  const menu = $("f-preset");
  const previous = menu.value;
  const builtin = el("optgroup", { label: "built in (the paper's cases)" });
  const saved = el("optgroup", { label: "saved" });
  for (const p of list) {
    state.presets[p.name] = p;
    const text = p.builtin === false ? `${p.name}${p.problem ? " (no longer valid)" : ""}` : p.name;
    (p.builtin === false ? saved : builtin).append(el("option", { value: p.name }, text));
  }
  menu.replaceChildren(builtin, ...(saved.children.length ? [saved] : []),
    el("option", { value: CUSTOM, hidden: true }, "custom (from a run)"));
  const want = select ?? (previous && state.presets[previous] ? previous : (state.presets.case3 ? "case3" : list[0] && list[0].name));
  menu.value = want || CUSTOM;
  if (select !== null || !state.form.loaded) loadPreset(menu.value);
  else showPresetInfo();
}

/** The preset menu's description line and the Delete button (saved presets only). */
function showPresetInfo() {
  const p = state.presets[$("f-preset").value];
  $("preset-desc").textContent = p ? (p.description || (p.builtin === false ? `saved ${fmtTime(p.created_at)}` : "")) : "settings taken from a run (no preset)";
  $("preset-delete").classList.toggle("hidden", !p || p.builtin !== false);
}

/** Put a preset's settings into the form (a built-in case starts in real time, to watch it). */
function loadPreset(name) {
  const p = state.presets[name];
  showPresetInfo();
  if (!p || !state.form.ui) return;
  const config = JSON.parse(JSON.stringify(p.config || {}));
  if (p.builtin !== false) config.pace = "realtime";
  state.form.ui.load(config);
  state.form.loaded = true;
}

/** Load the API's schema and build the start form from RunConfig. */
async function buildForm() {
  const doc = await api("GET", "/openapi.json");
  state.form.ui = new ConfigForm($("config-form"), doc, {
    check: async (config) => {
      try {
        await api("POST", "/api/configs/validate", { config });
        return [];
      } catch (err) {
        if (err.status === 422 && Array.isArray(err.detail)) return err.detail;
        throw err;
      }
    },
  });
}

/** The body of POST /api/runs for the form: its preset (if one is chosen) and every field. */
function runBody(config, presetName) {
  return presetName && state.presets[presetName] ? { preset: presetName, overrides: config } : { config };
}

/** The start message: ok (with the new run), bad, or progress; a failure drops the old run id. */
function startMessage(kind, text, runId = null) {
  const msg = $("start-msg");
  msg.className = kind ? `msg ${kind}` : "msg";
  if (runId) {
    msg.dataset.runId = runId;
    msg.replaceChildren("started run ", el("a", { href: `#run=${runId}`, title: runId }, el("code", {}, shortId(runId))), ` ${text}`);
  } else {
    delete msg.dataset.runId;
    msg.textContent = text;
  }
}

async function startRun(event) {
  event.preventDefault();
  const form = state.form.ui;
  if (!form) { startMessage("bad", "not started: the form is not ready (no schema)"); return; }
  const button = $("start-button");
  button.disabled = true;
  startMessage("", "checking…");
  try {
    await form.check();
    const problems = form.problems();
    if (problems.length) { startMessage("bad", `not started: ${problems.join("; ")}`); return; }
    startMessage("", "starting…");
    const run = await api("POST", "/api/runs", runBody(form.value, $("f-preset").value));
    startMessage("ok", `(${run.status})`, run.id);
    await refreshRuns();
  } catch (err) {
    startMessage("bad", err.status === 429 ? `queue full: ${err.message}` : `not started: ${err.message}`);
  } finally {
    button.disabled = false;
  }
}

/** Save the form as a named preset (in the server's database), then select it. */
async function savePreset() {
  const form = state.form.ui;
  const msg = $("preset-msg");
  const name = $("preset-name").value.trim();
  msg.className = "msg";
  if (!form || !name) { msg.className = "msg bad"; msg.textContent = "give the preset a name"; return; }
  try {
    await api("POST", "/api/presets", { name, description: $("preset-description").value.trim(), config: form.value });
    await loadPresets(name);
    msg.className = "msg ok";
    msg.textContent = `saved as “${name}”`;
  } catch (err) {
    msg.className = "msg bad";
    msg.textContent = `not saved: ${err.message}`;
  }
}

async function deletePreset() {
  const name = $("f-preset").value;
  const p = state.presets[name];
  if (!p || p.builtin !== false || !confirm(`Delete the saved preset “${name}”?`)) return;
  try {
    await api("DELETE", `/api/presets/${encodeURIComponent(name)}`);
    await loadPresets(state.presets.case3 ? "case3" : null);
    $("preset-msg").className = "msg ok";
    $("preset-msg").textContent = `deleted “${name}”`;
  } catch (err) {
    $("preset-msg").className = "msg bad";
    $("preset-msg").textContent = `not deleted: ${err.message}`;
  }
}

/** The settings a run started with, into the form (its preset selected if it still exists). */
function editFromRun(run) {
  if (!state.form.ui || !run || !run.config) return;
  const menu = $("f-preset");
  menu.value = run.preset && state.presets[run.preset] ? run.preset : CUSTOM;
  showPresetInfo();
  state.form.ui.load(run.config);
  startMessage("", `settings of run ${shortId(run.id)} loaded: change them, then press Start`);
  $("start-card").scrollIntoView({ behavior: "smooth", block: "start" });
}

/** Start a new run with exactly the settings a run started with. */
async function startAgain(run) {
  const msg = $("d-again-msg");
  msg.className = "msg";
  msg.textContent = "starting…";
  try {
    const body = run.preset && state.presets[run.preset] ? { preset: run.preset, overrides: run.config } : { config: run.config };
    const created = await api("POST", "/api/runs", body);
    msg.className = "msg ok";
    msg.replaceChildren("started run ", el("a", { href: `#run=${created.id}`, title: created.id }, el("code", {}, shortId(created.id))));
    msg.dataset.runId = created.id;
    await refreshRuns();
  } catch (err) {
    msg.className = "msg bad";
    msg.textContent = `not started: ${err.message}`;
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
 * Fetch GET /api/runs/{id} (events, and live.config while running: the live changes of
 * α and K) for new runs, runs whose status changed, and active runs at every refresh;
 * an ended run is fetched once.
 */
async function hydrate(list, prune) {
  const need = list.filter((r) => {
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
  const w1 = rangeCell(run);
  const now = currentParams(run);
  const alphaChanges = now.changes.filter((c) => c.name !== "K");
  const gainChanges = now.changes.filter((c) => c.name === "K");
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
    el("button", { type: "button", class: "button small", title: `Details of run ${run.id}`, onclick: () => openDetail(run.id) }, "Details"),
    active
      ? el("button", { type: "button", class: "button small danger stop", onclick: () => stopRun(run.id) }, "Stop")
      : el("button", { type: "button", class: "button small delete", onclick: () => deleteRun(run.id) }, "Delete"));
  const cells = [
    el("td", {}, check),
    el("td", { class: "id-cell" },
      el("a", { href: `#run=${run.id}`, class: "run-id", title: `${run.id} (details)` }, el("code", {}, shortId(run.id))),
      copyButton(run.id)),
    el("td", {}, run.preset || "custom", el("br"), fmtMethod(cfg)),
    el("td", {}, el("span", { class: `badge ${run.status}`, title: run.reason || "" }, run.status)),
    el("td", { class: "nowrap" }, fmtTime(run.created_at)),
    el("td", { class: "progress-cell" }, progress),
    usesAlpha(cfg)
      ? el("td", { class: "alpha" }, fmtAlpha({ alpha: now.alpha }), changeNote(alphaChanges, fmtAlpha(cfg)))
      : el("td", { class: "alpha", title: `${methodOf(cfg)} has no α` }, "—"),
    el("td", { class: "num gain" }, num(now.gain), changeNote(gainChanges, `K = ${num(cfg.gain)}`)),
    el("td", { class: "j0" }, fmtJ0(cfg)),
    el("td", { class: "num" }, active ? "…" : sig3(s.final_error_px)),
    el("td", { class: "num" }, active ? "…" : (s.settle_time_s === null ? "not settled" : num(s.settle_time_s))),
    el("td", { class: "share" }, active ? "…" : fmtShare(s)),
    el("td", { class: `range${w1.bad ? " outside" : ""}`, title: w1.title }, active ? "…" : w1.text),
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

// The server renders at most `max_figure_renders` figures at once and answers 429 (with
// Retry-After) beyond that, so figures are fetched through a small queue and retried.
const FIGURE_CONCURRENCY = 1; // figure requests in flight at once [-]
const FIGURE_RETRIES = 8;     // attempts after a 429 or 503 before a figure counts as failed [-]
let figuresInFlight = 0;
const figureQueue = [];

/** Run `task` once fewer than FIGURE_CONCURRENCY figure requests are in flight. */
function figureSlot(task) {
  return new Promise((resolve, reject) => {
    figureQueue.push(() => task().then(resolve, reject).finally(() => {
      figuresInFlight -= 1;
      nextFigure();
    }));
    nextFigure();
  });
}

function nextFigure() {
  while (figuresInFlight < FIGURE_CONCURRENCY && figureQueue.length) {
    figuresInFlight += 1;
    figureQueue.shift()();
  }
}

/** Seconds a 429/503 asks to wait (Retry-After in seconds), bounded to 1 … 10 s. */
function retryAfterMs(response) {
  const s = Number(response.headers.get("Retry-After"));
  return 1000 * Math.min(10, Math.max(1, Number.isFinite(s) ? s : 1));
}

/**
 * Fetch a figure (with the token, if any) through the queue; on 429/503 wait Retry-After
 * and try again. Resolves to an object URL of the PNG, or null when it cannot be had.
 */
async function fetchFigure(url) {
  for (let attempt = 0; attempt <= FIGURE_RETRIES; attempt += 1) {
    const response = await figureSlot(async () => {
      try { return await fetch(url, { headers: authHeaders() }); } catch { return null; }
    });
    if (response === null) return null;
    if (response.status === 429 || response.status === 503) {
      await new Promise((resolve) => setTimeout(resolve, retryAfterMs(response)));
      continue;
    }
    if (!response.ok) {
      if (response.status === 401 || response.status === 403) askTokenOnce();
      return null;
    }
    return URL.createObjectURL(await response.blob());
  }
  return null;
}

/** Ask for the token once for a burst of refused figures (not once per figure). */
let tokenAsked = 0;
function askTokenOnce() {
  if (Date.now() - tokenAsked < 30_000) return;
  tokenAsked = Date.now();
  askToken();
}

/** Point `img` at an object URL, freeing the one it showed before. */
function showBlob(img, blobUrl) {
  const old = img.src;
  img.src = blobUrl;
  img.classList.remove("failed");
  if (old.startsWith("blob:")) URL.revokeObjectURL(old);
}

/** Swap an <img> to a new figure only once the new one is in (no flicker). */
function loadImage(img, url, onDone) {
  fetchFigure(url).then((blobUrl) => {
    if (blobUrl) showBlob(img, blobUrl); else img.classList.add("failed");
    if (onDone) onDone(blobUrl !== null);
  });
}

/**
 * A detail figure: the server sizes it for the run's features × joints (no size given);
 * `n`: only the run's first n samples (a running run's figures, fetched one after another,
 * all end where the caption says), null: all of them.
 */
function figureUrl(id, kind, stamp, n) {
  const upto = n === null ? "" : `&n=${n}`;
  return `/api/runs/${encodeURIComponent(id)}/figures/${kind}.png?t=${stamp}${upto}`;
}

/**
 * Load the detail figures of `run` (KINDS) as one batch (of a running run, the same first
 * n_samples rows) and show them together once all are in, with the simulated time they
 * reach. While a batch loads, a further request waits for it (no pile-up on a slow server).
 */
async function loadFigures(run) {
  if (state.figureBusy) { state.figureAgain = true; return; }
  state.figureBusy = true;
  state.figureAgain = false;
  const id = run.id;
  state.figureId = id;
  const stamp = Date.now();
  state.lastFigureAt = stamp;
  const period = Number((run.config || {}).control_period_s) || 0.034;
  const n = Number(run.n_samples) || 0;
  const active = ACTIVE.has(run.status);
  try {
    const urls = KINDS.map((kind) => figureUrl(id, kind, stamp, active ? n : null));
    const blobs = await Promise.all(urls.map(fetchFigure));
    state.figureCostMs = Date.now() - stamp;
    if (state.detailId !== id) {
      blobs.forEach((b) => { if (b) URL.revokeObjectURL(b); });
      return;
    }
    KINDS.forEach((kind, i) => {
      const img = $(`d-fig-${kind}`);
      if (blobs[i]) showBlob(img, blobs[i]); else img.classList.add("failed");
    });
    const reach = n > 0 ? `t = ${((n - 1) * period).toFixed(1)} s` : "no samples yet";
    $("d-fig-time").textContent = active
      ? `figures at ${reach} (simulated; redrawn every ${(figurePeriodMs() / 1000).toFixed(0)} s while the run runs, drawn ${new Date(stamp).toLocaleTimeString()})`
      : `figures of the whole run: ${n > 0 ? `t = 0 … ${((n - 1) * period).toFixed(1)} s` : "no samples"}`;
    $("d-fig-time").title = `${n} samples of period ${period} s`;
  } finally {
    state.figureBusy = false;
    if (state.figureAgain && state.detailId) {
      const latest = state.details.get(state.detailId);
      state.figureAgain = false;
      // another run, or this one ended meanwhile: now; a running one: at its period
      const due = !latest || latest.id !== id || !ACTIVE.has(latest.status)
        || Date.now() - state.lastFigureAt >= figurePeriodMs();
      if (latest && due) loadFigures(latest);
    }
  }
}

/**
 * Refresh period of a running run's figures [ms]: FIGURE_ACTIVE_MS, or longer when a batch
 * takes long to draw (a 6 × 7 run's Ĵ grid takes seconds), so that the server's figure
 * process is idle at least half the time instead of drawing back to back.
 */
function figurePeriodMs() {
  return Math.max(FIGURE_ACTIVE_MS, FIGURE_IDLE_SHARE * state.figureCostMs);
}

function openDetail(id) {
  if (location.hash !== `#run=${id}`) { location.hash = `run=${id}`; return; }
  state.detailId = id;
  state.detailMissing = false;
  state.compareIds = null;
  $("compare-card").classList.add("hidden");
  $("detail-card").classList.remove("hidden");
  $("d-body").classList.add("hidden");
  $("d-missing").classList.add("hidden");
  $("d-id").textContent = id;
  $("d-id").title = id;
  $("d-status").textContent = "";
  $("d-status").className = "badge hidden";
  $("d-copy").classList.add("hidden");
  $("d-exports").replaceChildren();
  $("d-stop").classList.add("hidden");
  $("d-again-msg").textContent = "";
  detailActions(null); // until this run is loaded: else they would act on the run shown before
  for (const kind of KINDS) $(`d-fig-${kind}`).removeAttribute("src");
  $("d-fig-time").textContent = "";
  state.figureId = null;
  state.figureAgain = false;
  state.lastFigureAt = 0;
  state.figureCostMs = 0;
  state.wasActive = false;
  $("d-camera").removeAttribute("src");
  $("d-camera-box").classList.add("hidden");
  if (RUN_ID_RE.test(id)) refreshDetail();
  else showMissing(id, "run ids are 32 hex digits, 0-9 and a-f");
  renderRuns();
  $("detail-card").scrollIntoView({ behavior: "smooth", block: "start" });
}

/**
 * The run page's Start again and Edit buttons act on `run`; with null they are disabled
 * (a run not loaded yet, or no such run).
 */
function detailActions(run) {
  $("d-again").disabled = !run;
  $("d-edit").disabled = !run;
  $("d-again").onclick = run ? () => startAgain(run) : null;
  $("d-edit").onclick = run ? () => editFromRun(run) : null;
}

/** The detail card of an id that names no run: a message, no figures. */
function showMissing(id, why) {
  state.detailMissing = true;
  detailActions(null);
  $("d-body").classList.add("hidden");
  $("d-copy").classList.add("hidden");
  $("d-status").className = "badge hidden";
  $("d-stop").classList.add("hidden");
  $("d-exports").replaceChildren();
  const box = $("d-missing");
  box.replaceChildren(`no such run: `, el("code", {}, id), why ? ` (${why})` : "");
  box.classList.remove("hidden");
}

function closeDetail() {
  state.detailId = null;
  state.detailMissing = false;
  $("detail-card").classList.add("hidden");
  if (location.hash.startsWith("#run=")) history.replaceState(null, "", location.pathname);
  renderRuns();
}

function kv(dl, pairs) {
  dl.replaceChildren(...pairs.flatMap(([k, v]) => [el("dt", {}, k), el("dd", {}, v)]));
}

/** A cell of a number with its unit in the header; "…" while the run runs, "—" without a value. */
function numCell(value, active, fmt = num) {
  const text = value === null || value === undefined ? (active ? "…" : "—") : fmt(value);
  return el("td", { class: "num" }, text);
}

/**
 * One row per active joint: its Φ2 range and what it reached, the largest excursion
 * beyond it, its share of the motion and its torque (the run's summary, once it ended).
 */
function renderJointTable(cfg, s, active) {
  const joints = (s.joints && s.joints.length ? s.joints : (cfg.active_joints || []).map((j) => JOINTS[j - 1])) || [];
  const pct = (v) => num(100 * v, 3);
  const rows = joints.map((name) => {
    const use = (s.joint_ranges || {})[name];
    const range = use ? use.range_deg : (cfg.joint_ranges_deg || {})[name];
    const outside = use && use.samples_outside > 0;
    return el("tr", { dataset: { joint: name }, class: outside ? "outside" : null },
      el("th", { scope: "row" }, name.toUpperCase(), " ", el("span", { class: "hint" }, `(joint ${JOINTS.indexOf(name) + 1})`)),
      el("td", { class: "nowrap" }, range ? `${num(range[0])} … ${num(range[1])}` : "none"),
      el("td", { class: "nowrap" }, use ? `${num(use.min_reached_deg, 4)} … ${num(use.max_reached_deg, 4)}` : (active ? "…" : "—")),
      numCell(use ? use.max_excursion_deg : null, active),
      numCell(use ? use.samples_outside : null, active, String),
      numCell((s.motion_share || {})[name], active, pct),
      numCell((s.measured_motion_share || {})[name], active, pct),
      numCell((s.total_motion_deg || {})[name], active),
      numCell((s.rms_tau_Nm || {})[name], active, sig3),
      numCell((s.peak_abs_tau_Nm || {})[name], active, sig3));
  });
  $("d-joints-body").replaceChildren(...(rows.length ? rows : [el("tr", {}, el("td", { colspan: 10, class: "hint" }, "no active joints"))]));
}

/** One row per feature: its final |e| [px] (the run's summary, once it ended). */
function renderFeatureTable(cfg, s, active) {
  const features = (s.features && s.features.length ? s.features : cfg.features) || [];
  const tol = Number(cfg.settle_tolerance_px);
  const rows = features.map((name, i) => {
    const e = (s.final_abs_error_px || {})[name];
    return el("tr", { dataset: { feature: name } },
      el("th", { scope: "row" }, el("code", {}, name)),
      el("td", { class: "num" }, String(i + 1)),
      numCell(e, active, sig3),
      el("td", {}, e === null || e === undefined ? (active ? "…" : "—") : (Number.isFinite(tol) && e < tol ? `below ${num(tol)} px` : `not below ${num(tol)} px`)));
  });
  $("d-features-body").replaceChildren(...(rows.length ? rows : [el("tr", {}, el("td", { colspan: 4, class: "hint" }, "no features"))]));
}

async function refreshDetail() {
  const id = state.detailId;
  if (!id || state.detailMissing) return;
  let run;
  try { run = await api("GET", `/api/runs/${encodeURIComponent(id)}`); } catch (err) {
    if (id !== state.detailId) return;
    if (err.status === 404) showMissing(id, state.figureId ? "it was deleted" : "unknown id");
    else if (err.status === 422) showMissing(id, "run ids are 32 hex digits, 0-9 and a-f");
    else $("d-reason").textContent = `refresh failed: ${err.message}`;
    return;
  }
  if (id !== state.detailId) return;
  state.details.set(run.id, run);
  $("d-missing").classList.add("hidden");
  $("d-body").classList.remove("hidden");
  const cfg = run.config || {};
  const s = run.summary || {};
  const active = ACTIVE.has(run.status);
  const params = currentParams(run);
  $("d-id").textContent = run.id;
  $("d-id").title = `run id ${run.id}`;
  $("d-copy").classList.remove("hidden");
  $("d-copy").onclick = async () => {
    if (await copyText(run.id)) {
      $("d-copy").textContent = "copied";
      setTimeout(() => { $("d-copy").textContent = "copy id"; }, COPIED_MS);
    }
  };
  $("d-status").textContent = run.status;
  $("d-status").className = `badge ${run.status}`;
  $("d-reason").textContent = [
    run.preset ? `preset ${run.preset}` : "custom config",
    `created ${fmtTime(run.created_at)}`,
    run.started_at ? `started ${fmtTime(run.started_at)}` : null,
    run.ended_at ? `ended ${fmtTime(run.ended_at)}` : null,
    run.reason ? (run.status === "queued" ? run.reason : `reason: ${run.reason}`) : null,
  ].filter(Boolean).join(" · ");
  $("d-exports").replaceChildren(exportLinks(run.id));
  $("d-stop").classList.toggle("hidden", !active);
  detailActions(run);
  $("d-stop").onclick = () => stopRun(run.id);
  const ranges = Object.entries(cfg.joint_ranges_deg || {})
    .map(([j, [lo, hi]]) => `${j.toUpperCase()} ${num(lo)}–${num(hi)}`).join(", ") || "none";
  const alphaChanges = params.changes.filter((c) => c.name !== "K");
  const gainChanges = params.changes.filter((c) => c.name === "K");
  kv($("d-config"), [
    ["control method", fmtMethod(cfg)],
    ["feed-forward", cfg.feedforward ? "on: u += J#·(x_d(k+1) − x_d(k))" : "off"],
    ...(methodOf(cfg) === "adaptive_gradient_projection" ? [["k_H [deg² per period]", num(cfg.k_H_deg2)]] : []),
    ...(methodOf(cfg) === "adaptive_wln" ? [["WLN weight cap [-]", num(cfg.wln_cap)]] : []),
    ["active joints", (cfg.active_joints || []).map((j) => JOINTS[j - 1].toUpperCase()).join(", ")],
    ["features", (cfg.features || []).join(", ") + " [px]"],
    ["α = (α1, α2, α3)", el("span", {}, `${fmtAlpha({ alpha: params.alpha })} [-, deg², -]`,
      alphaChanges.length ? `, started ${fmtAlpha(cfg)}` : null, changeNote(alphaChanges, fmtAlpha(cfg)))],
    ["gain K [-]", el("span", {}, num(params.gain),
      gainChanges.length ? `, started ${num(cfg.gain)}` : null, changeNote(gainChanges, `K = ${num(cfg.gain)}`))],
    ["Ĵ(0) [px/deg]", fmtJ0(cfg)],
    ["ρ [deg²]", num(cfg.rho)],
    ["Φ2 ranges [deg]", ranges],
    ["feature source", cfg.feature_source],
    ["pace", cfg.pace],
    ["duration [s]", num(cfg.duration_s)],
    ["period T [s]", num(cfg.control_period_s)],
  ]);
  const prog = progressOf(run);
  const worst = worstExcursion(s.joint_ranges);
  const counts = ["dropped", "occluded", "lost"].map((k) => `${k} ${s[`${k}_cycles`] ?? "—"}`).join(" · ");
  kv($("d-summary"), [
    ["simulated [s]", prog.done === null ? "—" : `${prog.done.toFixed(2)} of ${num(prog.duration)}`],
    ["final |e| [px] (largest)", sig3(s.final_error_px)],
    ["settle time [s]", s.settle_time_s === null ? "not settled" : num(s.settle_time_s)],
    ["largest range excursion [deg]", !worst ? "—" : (worst.excursion > 0 ? `${worst.joint.toUpperCase()} ${num(worst.excursion)} beyond ${num(worst.use.range_deg[0])}–${num(worst.use.range_deg[1])}` : "0 (every ranged joint stayed inside)")],
    ["Ĵ(0) measured [px/deg]", Array.isArray(s.J0_measured) ? fmtJ0({ J0: s.J0_measured }) : (cfg.J0_init && cfg.J0_init.kind === "explore" ? "…" : "given (see the settings)")],
    ["exploration [cycles]", s.explore_cycles ?? "—"],
    ["cycles without a measurement [-]", counts],
    ["RMS tracking error [px]", sig3(s.rms_track_err_px)],
    ["cycles per wall second [1/s]", sig3(s.cycles_per_wall_s)],
    ["real-time factor [-]", sig3(s.realtime_factor)],
  ]);
  renderJointTable(cfg, s, active);
  renderFeatureTable(cfg, s, active);
  const events = run.events || [];
  $("d-events").replaceChildren(...(events.length ? events.map((e) => el("tr", {},
    el("td", { class: "num" }, e.t_s === null || e.t_s === undefined ? "—" : num(e.t_s, 4)),
    el("td", {}, e.kind),
    el("td", {}, el("code", {}, JSON.stringify(e.payload || {}))))) : [el("tr", {}, el("td", { colspan: 3, class: "hint" }, "no events"))]));
  const now = Date.now();
  const ended = state.wasActive && !active;  // reload once more with the final samples
  const elapsed = now - state.lastFigureAt >= figurePeriodMs();
  const wide = (cfg.features || []).length * (cfg.active_joints || []).length > 4;
  $("d-figures").classList.toggle("wide", wide); // a big m × n: one figure a row
  if (state.figureId !== run.id || ended || (active && elapsed)) loadFigures(run);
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
    if (!r) return shortId(id);
    const p = currentParams(r);
    const changed = p.changes.length ? ` (α, K changed live: started α=${fmtAlpha(r.config)} K=${num(r.config.gain)})` : "";
    return `${shortId(id)} ${r.preset || "custom"} α=${fmtAlpha({ alpha: p.alpha })} K=${num(p.gain)}${changed} (${r.status})`;
  }).join(" | ");
  const bad = ids.filter((id) => !RUN_ID_RE.test(id));
  for (const kind of KINDS) $(`c-fig-${kind}`).removeAttribute("src");
  $("c-figures").classList.toggle("hidden", bad.length > 0 || ids.length < 2);
  $("c-figures").classList.toggle("wide", ids.some((id) => {  // a big m × n: one figure a row
    const cfg = (state.runs.get(id) || {}).config || {};
    return (cfg.features || []).length * (cfg.active_joints || []).length > 4;
  }));
  if (bad.length || ids.length < 2) {
    $("c-runs").textContent = bad.length ? `no such run: ${bad.join(", ")} (a run id has 32 hex digits)` : "tick two or more runs to compare";
    $("c-runs").className = "msg bad";
    return;
  }
  $("c-runs").className = "hint";
  const q = encodeURIComponent(ids.join(","));
  const stamp = Date.now();
  for (const kind of KINDS) {
    loadImage($(`c-fig-${kind}`), `/api/compare.png?ids=${q}&kind=${kind}&t=${stamp}`, (ok) => {
      if (!ok && state.compareIds === ids) {
        $("c-runs").textContent = `no figure: one of these ids names no run (${ids.map(shortId).join(", ")})`;
        $("c-runs").className = "msg bad";
      }
    });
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
  $("f-preset").addEventListener("change", () => loadPreset($("f-preset").value));
  $("preset-save").addEventListener("click", savePreset);
  $("preset-delete").addEventListener("click", deletePreset);
  $("status-filter").addEventListener("change", refreshRuns);
  $("compare-button").addEventListener("click", () => {
    const ids = state.order.filter((id) => state.selected.has(id)).reverse(); // oldest first
    openCompare(ids);
  });
  $("d-close").addEventListener("click", closeDetail);
  $("c-close").addEventListener("click", closeCompare);
  $("token-button").addEventListener("click", askToken);
  document.addEventListener("click", authDownload);
  window.addEventListener("hashchange", route);
  setInterval(loadHealth, 15000);
  buildForm()
    .catch((err) => startMessage("bad", `the start form needs the API schema: ${err.message}`))
    .then(() => loadPresets())
    .catch((err) => startMessage("bad", `presets unavailable: ${err.message}`));
  // the statuses and the methods first: they tell active runs and what α means
  Promise.all([loadHealth(), loadMethods()]).then(refreshRuns).then(route);
}

document.addEventListener("DOMContentLoaded", init);
