// The start form, generated from the REST API's own schema (RunConfig in /openapi.json), so it
// covers every field and never drifts: a field added to RunConfig shows up by itself (in its
// group if GROUPS names it, else under "More settings"). Each widget follows the field's JSON
// schema (numbers with their bounds, enums, booleans, tuples, lists, the discriminated target
// schedule, nested objects, maps); messages come from the server's validator
// (POST /api/configs/validate), shown at the field they name. Vanilla JS, no build step.
"use strict";

/* exported ConfigForm */

const GROUPS = [
  ["task", "Task", ["method", "feedforward", "k_H_deg2", "wln_cap", "active_joints", "features", "gain", "joint_ranges_deg", "strict_limits", "settle_tolerance_px"]],
  ["estimator", "Estimator", ["J0", "rho", "estimator", "W_diag", "forgetting"]],
  ["weights", "Weights Φ", ["alpha", "eps2", "eps3", "epsilon", "phi2_cap"]],
  ["target", "Target schedule", ["target"]],
  ["camera", "Camera and tracker", ["feature_source", "image_width_px", "image_height_px", "tracker", "noise_px", "latency_frames", "seed"]],
  ["timing", "Timing", ["pace", "duration_s", "control_period_s", "physics_timestep_s"]],
];
const OTHER_GROUP = ["other", "More settings", []];
const JOINT_LABELS = ["S1", "S2", "S3", "E1", "E2", "W1", "W2"];
const CHECK_DELAY_MS = 250; // the server checks the form this long after the last edit [ms]

const clone = (v) => (v === undefined ? undefined : JSON.parse(JSON.stringify(v)));
const pathKey = (path) => path.join(".");
const pathId = (path) => `f-${path.join("-")}`;

/** The tuple of strings a (number) field's bounds allow, e.g. "> 0 and ≤ 2". */
function boundsOf(schema) {
  const b = {};
  if (typeof schema.exclusiveMinimum === "number") Object.assign(b, { min: schema.exclusiveMinimum, minExclusive: true });
  else if (typeof schema.minimum === "number") Object.assign(b, { min: schema.minimum, minExclusive: false });
  if (typeof schema.exclusiveMaximum === "number") Object.assign(b, { max: schema.exclusiveMaximum, maxExclusive: true });
  else if (typeof schema.maximum === "number") Object.assign(b, { max: schema.maximum, maxExclusive: false });
  return b;
}

/** What is wrong with a typed number for a schema ("" when nothing): the schema's bounds. */
function numberProblem(text, schema) {
  if (String(text).trim() === "" || !Number.isFinite(Number(text))) return "must be a number";
  const v = Number(text);
  if (schema.type === "integer" && !Number.isInteger(v)) return "must be an integer";
  const b = boundsOf(schema);
  if (b.min !== undefined && (b.minExclusive ? v <= b.min : v < b.min)) return `must be ${b.minExclusive ? ">" : "≥"} ${b.min}`;
  if (b.max !== undefined && (b.maxExclusive ? v >= b.max : v > b.max)) return `must be ${b.maxExclusive ? "<" : "≤"} ${b.max}`;
  return "";
}

/** Numbers typed as "1, -2.5, 3e-2" (empty: []); null when one is not a number. */
function parseList(text) {
  const parts = String(text).split(/[,\s;]+/).filter(Boolean);
  const values = parts.map(Number);
  return values.every(Number.isFinite) ? values : null;
}

/** x_d(t) − x(0) (or x_d(t) for 'absolute') of a target for feature i at time t [px]. */
function targetValue(target, t, i) {
  const s = (target && target.schedule) || {};
  if (s.kind === "steps") {
    let v = 0;
    for (const step of s.steps || []) if (t + 1e-9 >= step.t_s) v = (step.offset_px || [])[i] ?? 0;
    return v;
  }
  if (s.kind === "sine") {
    const base = (s.offset_px || [])[i] ?? 0;
    const a = (s.amplitude_px || [])[i] ?? 0;
    const period = Number(s.period_s) > 0 ? Number(s.period_s) : 1;
    return base + a * Math.sin((2 * Math.PI * t) / period + ((Number(s.phase_deg) || 0) * Math.PI) / 180);
  }
  return (s.offset_px || [])[i] ?? 0;
}

class ConfigForm {
  /**
   * @param {HTMLElement} root where the groups go
   * @param {object} doc the OpenAPI document (/openapi.json)
   * @param {object} hooks {onChange(value), check(value) -> Promise<[{loc, msg}]>}
   */
  constructor(root, doc, hooks) {
    this.root = root;
    this.defs = doc.components.schemas;
    this.schema = this.defs.RunConfig;
    this.hooks = hooks;
    this.value = {};
    this.clientErrors = new Map(); // path key -> message (typed text that is not a value)
    this.serverErrors = [];        // [{path, msg}] from the server's validator
    this.generalErrors = [];       // messages that name no rendered field
    this.timer = null;
    this.seq = 0;
    this.checked = Promise.resolve();
  }

  resolve(schema) {
    let s = schema || {};
    while (s.$ref) s = this.defs[s.$ref.split("/").pop()] || {};
    return s;
  }

  /** The schema's default for a (resolved) schema, or a value that fits its type. */
  defaultFor(schema) {
    const s = this.resolve(schema);
    if (s.default !== undefined) return clone(s.default);
    if (s.const !== undefined) return s.const;
    if (s.oneOf && s.discriminator) return this.defaultFor(s.oneOf[0]);
    if (s.anyOf) return null;
    if (s.enum) return s.enum[0];
    if (s.type === "object") {
      const out = {};
      for (const [k, p] of Object.entries(s.properties || {})) out[k] = this.defaultFor(p);
      return out;
    }
    if (s.type === "array") return s.prefixItems ? s.prefixItems.map((p) => this.defaultFor(p)) : [];
    if (s.type === "boolean") return false;
    if (s.type === "number" || s.type === "integer") return boundsOf(s).min ?? 0;
    return "";
  }

  /** Put a configuration into the form (a copy); draw it; have it checked. */
  load(config) {
    this.value = clone(config) || {};
    for (const [k, p] of Object.entries(this.schema.properties || {})) {
      if (!(k in this.value)) this.value[k] = this.defaultFor(p);
    }
    this.clientErrors.clear();
    this.render();
    this.changed();
  }

  get(path) { return path.reduce((o, k) => (o === null || o === undefined ? undefined : o[k]), this.value); }

  set(path, v) {
    let o = this.value;
    for (const k of path.slice(0, -1)) o = o[k];
    o[path[path.length - 1]] = v;
  }

  // ------------------------------------------------------------------ drawing
  render() {
    const props = this.schema.properties || {};
    const placed = new Set();
    const groups = GROUPS.map(([id, title, names]) => [id, title, names.filter((n) => n in props)]);
    for (const [, , names] of groups) names.forEach((n) => placed.add(n));
    const rest = Object.keys(props).filter((n) => !placed.has(n));
    if (rest.length) groups.push([OTHER_GROUP[0], OTHER_GROUP[1], rest]);
    const active = document.activeElement && document.activeElement.id;
    this.root.replaceChildren(...groups.filter(([, , n]) => n.length).map(([id, title, names]) => {
      const box = el("fieldset", { class: `group group-${id}`, dataset: { group: id } }, el("legend", {}, title));
      const grid = el("div", { class: "group-grid" });
      for (const name of names) grid.append(this.field([name], props[name]));
      box.append(grid);
      if (id === "target") box.append(this.preview());
      return box;
    }));
    if (active && document.getElementById(active)) document.getElementById(active).focus();
    this.showErrors();
    this.drawPreview();
  }

  /** One field: its label (name, the schema's description with the unit), widget, message. */
  field(path, schema) {
    const s = this.resolve(schema);
    const name = path[path.length - 1];
    const description = schema.description || s.description || "";
    const wide = this.isWide(path, s);
    const box = el("div", { class: `field${wide ? " wide" : ""}`, dataset: { path: pathKey(path) } });
    const label = el("label", { for: pathId(path), class: "field-label" }, el("code", {}, String(name)));
    if (description) label.append(el("span", { class: "desc" }, description));
    box.append(label, this.widget(path, s), el("div", { class: "field-error", role: "alert" }));
    return box;
  }

  isWide(path, s) {
    if (s.oneOf || (s.type === "object" && (s.properties || s.additionalProperties))) return true;
    const name = path[path.length - 1];
    return name === "J0" || name === "steps";
  }

  widget(path, s) {
    const name = path[path.length - 1];
    const value = this.get(path);
    if (s.oneOf && s.discriminator) return this.union(path, s);
    if (s.anyOf) return this.optional(path, s);
    if (s.enum) return this.select(path, s.enum, value);
    if (s.const !== undefined) return el("input", { id: pathId(path), value: String(s.const), readonly: true });
    if (s.type === "boolean") {
      const box = el("input", { id: pathId(path), type: "checkbox" });
      box.checked = Boolean(value);
      box.addEventListener("change", () => { this.set(path, box.checked); this.changed(); });
      return el("span", { class: "check" }, box);
    }
    if (s.type === "number" || s.type === "integer") return this.number(path, s, value);
    if (s.type === "array") {
      if (s.prefixItems) return this.tuple(path, s);
      const items = this.resolve(s.items);
      if (items.enum) return this.checks(path, items.enum.map((v) => [v, String(v)]));
      if (name === "active_joints" && items.type === "integer") {
        return this.checks(path, JOINT_LABELS.map((label, i) => [i + 1, label]), true);
      }
      if (name === "J0") return this.matrix(path);
      if (items.type === "object") return this.rows(path, items);
      if (items.type === "array") return this.matrix(path);
      return this.list(path, s);
    }
    if (s.type === "object" && s.properties) {
      const box = el("div", { class: "sub-grid" });
      for (const [k, p] of Object.entries(s.properties)) box.append(this.field([...path, k], p));
      return box;
    }
    if (s.type === "object" && s.additionalProperties) return this.map(path, this.resolve(s.additionalProperties));
    const input = el("input", { id: pathId(path), value: value ?? "" });
    input.addEventListener("input", () => { this.set(path, input.value); this.changed(); });
    return input;
  }

  number(path, s, value, id = pathId(path)) {
    const b = boundsOf(s);
    const input = el("input", {
      id, type: "number", step: s.type === "integer" ? "1" : "any", inputmode: "decimal",
      min: b.min, max: b.max,
    });
    input.value = value === null || value === undefined ? "" : String(value);
    input.addEventListener("input", () => {
      const problem = numberProblem(input.value, s);
      if (problem) this.clientErrors.set(pathKey(path), problem);
      else this.clientErrors.delete(pathKey(path));
      input.setCustomValidity(problem);
      if (!problem) this.set(path, Number(input.value));
      this.changed(false);
    });
    return input;
  }

  select(path, options, value) {
    const select = el("select", { id: pathId(path) }, ...options.map((o) => el("option", { value: String(o) }, String(o))));
    select.value = String(value);
    select.addEventListener("change", () => {
      const chosen = options.find((o) => String(o) === select.value);
      this.set(path, chosen);
      this.changed();
    });
    return select;
  }

  /** A tuple (prefixItems): one number box per entry, e.g. α = (α1, α2, α3). */
  tuple(path, s) {
    const box = el("div", { class: "tuple" });
    s.prefixItems.forEach((item, i) => {
      const input = this.number([...path, i], this.resolve(item), (this.get(path) || [])[i], `${pathId(path)}-${i}`);
      box.append(el("label", { class: "inline small" }, `${i + 1}`, input));
    });
    return box;
  }

  /** A list of choices (features, active joints) as checkboxes, kept in the schema's order. */
  checks(path, options, reshape = false) {
    const box = el("div", { class: "checks", id: pathId(path) });
    const current = new Set(this.get(path) || []);
    for (const [v, label] of options) {
      const input = el("input", { type: "checkbox", value: String(v), id: `${pathId(path)}-${v}` });
      input.checked = current.has(v);
      input.addEventListener("change", () => {
        const chosen = options.map(([o]) => o).filter((o) => box.querySelector(`input[value="${o}"]`).checked);
        this.set(path, chosen);
        if (reshape || path[0] === "features") this.reshape();
        this.render();
        this.changed();
      });
      box.append(el("label", { class: "inline" }, input, label));
    }
    return box;
  }

  /** Numbers as a comma-separated list, e.g. amplitude_px = "20" or "20, 10". */
  list(path, s) {
    const input = el("input", { id: pathId(path), value: (this.get(path) || []).join(", "), placeholder: "e.g. 20, 10" });
    input.addEventListener("input", () => {
      const values = parseList(input.value);
      const item = this.resolve(s.items);
      const bad = values === null ? "must be numbers separated by commas" : values.map((v) => numberProblem(v, item)).find(Boolean);
      if (bad) this.clientErrors.set(pathKey(path), bad); else this.clientErrors.delete(pathKey(path));
      if (!bad) this.set(path, values);
      this.changed(false);
    });
    return input;
  }

  /** A value or nothing (null, the schema's "anyOf [X, null]"): a "set" box and X's widget. */
  optional(path, s) {
    const inner = (s.anyOf || []).map((x) => this.resolve(x)).find((x) => x.type !== "null") || {};
    const value = this.get(path);
    const on = el("input", { type: "checkbox", id: `${pathId(path)}-set` });
    on.checked = value !== null && value !== undefined;
    on.addEventListener("change", () => {
      this.set(path, on.checked ? this.optionalDefault(path, inner) : null);
      this.render();
      this.changed();
    });
    const box = el("div", { class: "optional" }, el("label", { class: "inline" }, on, on.checked ? "set:" : "not set (default)"));
    if (on.checked) box.append(this.widget(path, inner));
    return box;
  }

  optionalDefault(path, inner) {
    const name = path[path.length - 1];
    const n = (this.value.active_joints || []).length;
    const m = (this.value.features || []).length;
    if (inner.type === "array" && name === "W_diag") return Array(n).fill(1);
    if (inner.type === "array" && name.endsWith("_px")) return Array(m).fill(0);
    return this.defaultFor(inner);
  }

  /** A discriminated union (the target schedule): its kind, then that kind's fields. */
  union(path, s) {
    const key = s.discriminator.propertyName;
    const kinds = Object.keys(s.discriminator.mapping);
    const value = this.get(path) || {};
    const kind = value[key] || kinds[0];
    const select = el("select", { id: `${pathId(path)}-${key}` }, ...kinds.map((k) => el("option", { value: k }, k)));
    select.value = kind;
    select.addEventListener("change", () => {
      this.set(path, this.variantDefault(s, select.value));
      this.render();
      this.changed();
    });
    const variant = this.resolve({ $ref: s.discriminator.mapping[kind] });
    const box = el("div", { class: "union" }, el("label", { class: "inline", for: select.id }, `${key}:`, select));
    const grid = el("div", { class: "sub-grid" });
    for (const [k, p] of Object.entries(variant.properties || {})) {
      if (k !== key) grid.append(this.field([...path, k], p));
    }
    box.append(grid);
    return box;
  }

  /** A new value of one kind of a union, shaped for the features (m values per entry). */
  variantDefault(union, kind) {
    const m = Math.max(1, (this.value.features || []).length);
    const duration = Number(this.value.duration_s) || 30;
    if (kind === "sine") return { kind, amplitude_px: Array(m).fill(20), period_s: Math.min(10, duration), offset_px: null, phase_deg: 0 };
    if (kind === "steps") return { kind, steps: [{ t_s: 1, offset_px: Array(m).fill(-20) }, { t_s: duration / 2, offset_px: Array(m).fill(20) }] };
    const out = this.defaultFor({ $ref: union.discriminator.mapping[kind] });
    out.kind = kind;
    if (Array.isArray(out.offset_px)) out.offset_px = Array(m).fill(0);
    return out;
  }

  /** A matrix; Ĵ(0) is features × active joints, labelled, reshaped when they change. */
  matrix(path) {
    const rows = this.get(path) || [];
    const isJ0 = path[path.length - 1] === "J0";
    const feats = this.value.features || [];
    const joints = this.value.active_joints || [];
    const table = el("table", { class: "matrix", id: pathId(path) });
    if (isJ0) table.append(el("tr", {}, el("th", {}, ""), ...joints.map((j) => el("th", {}, JOINT_LABELS[j - 1] || `j${j}`))));
    rows.forEach((row, r) => {
      const tr = el("tr", {}, el("th", {}, isJ0 ? (feats[r] || `row ${r + 1}`) : `row ${r + 1}`));
      row.forEach((v, c) => {
        tr.append(el("td", {}, this.number([...path, r, c], { type: "number" }, v, `${pathId(path)}-${r}-${c}`)));
      });
      table.append(tr);
    });
    return table;
  }

  /** A list of objects (the steps of a schedule): a row each, add and remove. */
  rows(path, itemSchema) {
    const items = this.get(path) || [];
    const props = Object.entries(itemSchema.properties || {});
    const table = el("table", { class: "rows", id: pathId(path) },
      el("tr", {}, ...props.map(([k, p]) => el("th", { title: p.description || "" }, `${k}${p.description && /\[.*\]$/.test(p.description) ? ` ${p.description.match(/\[.*\]$/)[0]}` : ""}`)), el("th", {}, "")));
    items.forEach((item, i) => {
      const tr = el("tr", {});
      for (const [k, p] of props) {
        const s = this.resolve(p);
        const cell = el("td", { class: "cell", dataset: { path: pathKey([...path, i, k]) } });
        if (s.type === "array") {
          const input = el("input", { id: `${pathId(path)}-${i}-${k}`, value: (item[k] || []).join(", ") });
          input.addEventListener("input", () => {
            const values = parseList(input.value);
            if (values === null) this.clientErrors.set(pathKey([...path, i, k]), "must be numbers separated by commas");
            else { this.clientErrors.delete(pathKey([...path, i, k])); this.set([...path, i, k], values); }
            this.changed(false);
          });
          cell.append(input);
        } else cell.append(this.number([...path, i, k], s, item[k], `${pathId(path)}-${i}-${k}`));
        cell.append(el("div", { class: "field-error" }));
        tr.append(cell);
      }
      tr.append(el("td", {}, el("button", {
        type: "button", class: "button small", title: "Remove this row",
        onclick: () => { items.splice(i, 1); this.render(); this.changed(); },
      }, "−")));
      table.append(tr);
    });
    const add = el("button", {
      type: "button", class: "button small", id: `${pathId(path)}-add`,
      onclick: () => {
        const last = items[items.length - 1];
        const next = last ? clone(last) : this.defaultFor(itemSchema);
        if (last && typeof next.t_s === "number") next.t_s = last.t_s + 1;
        items.push(next);
        this.set(path, items);
        this.render();
        this.changed();
      },
    }, "+ row");
    return el("div", { class: "rows-box" }, el("div", { class: "rows-scroll" }, table), add);
  }

  /** A map (joint_ranges_deg: joint name → (min, max)): one row per entry, add and remove. */
  map(path, valueSchema) {
    const obj = this.get(path) || {};
    const box = el("div", { class: "map", id: pathId(path) });
    const joints = path[path.length - 1] === "joint_ranges_deg";
    for (const key of Object.keys(obj)) {
      const row = el("div", { class: "map-row", dataset: { path: pathKey([...path, key]) } }, el("code", {}, joints ? key.toUpperCase() : key));
      if (valueSchema.prefixItems) {
        valueSchema.prefixItems.forEach((item, i) => {
          row.append(this.number([...path, key, i], this.resolve(item), obj[key][i], `${pathId(path)}-${key}-${i}`));
        });
      }
      row.append(el("button", {
        type: "button", class: "button small", title: `Remove ${key}`,
        onclick: () => { delete obj[key]; this.render(); this.changed(); },
      }, "−"), el("div", { class: "field-error" }));
      box.append(row);
    }
    const names = joints
      ? (this.value.active_joints || []).map((j) => JOINT_LABELS[j - 1].toLowerCase()).filter((n) => !(n in obj))
      : [];
    if (joints) {
      if (names.length) {
        const pick = el("select", { id: `${pathId(path)}-new` }, ...names.map((n) => el("option", { value: n }, n.toUpperCase())));
        box.append(el("div", { class: "map-add" }, pick, el("button", {
          type: "button", class: "button small", id: `${pathId(path)}-add`,
          onclick: () => { obj[pick.value] = [-30, 30]; this.set(path, obj); this.render(); this.changed(); },
        }, "+ range")));
      }
    } else {
      const key = el("input", { id: `${pathId(path)}-new`, placeholder: "name" });
      box.append(el("div", { class: "map-add" }, key, el("button", {
        type: "button", class: "button small",
        onclick: () => { if (key.value) { obj[key.value] = this.defaultFor(valueSchema); this.set(path, obj); this.render(); this.changed(); } },
      }, "+")));
    }
    return box;
  }

  /** Keep the shaped fields in step with the features (m) and active joints (n). */
  reshape() {
    const v = this.value;
    const m = (v.features || []).length;
    const n = (v.active_joints || []).length;
    const fit = (arr, len, fill) => Array.from({ length: len }, (_, i) => (Array.isArray(arr) && i < arr.length ? arr[i] : fill));
    const old = Array.isArray(v.J0) ? v.J0 : [];
    v.J0 = Array.from({ length: m }, (_, r) => fit(old[r], n, 0));
    if (Array.isArray(v.W_diag)) v.W_diag = fit(v.W_diag, n, 1);
    const active = new Set((v.active_joints || []).map((j) => JOINT_LABELS[j - 1].toLowerCase()));
    for (const key of Object.keys(v.joint_ranges_deg || {})) if (!active.has(key)) delete v.joint_ranges_deg[key];
    const s = v.target && v.target.schedule;
    if (s) {
      for (const k of ["offset_px", "amplitude_px"]) if (Array.isArray(s[k])) s[k] = fit(s[k], m, s[k][0] ?? 0);
      for (const step of s.steps || []) step.offset_px = fit(step.offset_px, m, (step.offset_px || [])[0] ?? 0);
    }
  }

  // ------------------------------------------------------------------ the target preview
  preview() {
    return el("figure", { class: "preview" },
      el("canvas", { id: "target-preview", width: 420, height: 130 }),
      el("figcaption", {}, "Preview: x_d − x(0) [px] ('absolute': x_d [px]) per feature over the run, t [s]"));
  }

  drawPreview() {
    const canvas = document.getElementById("target-preview");
    if (!canvas) return;
    const ctx = canvas.getContext("2d");
    const w = canvas.width;
    const h = canvas.height;
    const pad = { l: 38, r: 8, t: 8, b: 20 };
    ctx.clearRect(0, 0, w, h);
    const duration = Number(this.value.duration_s) > 0 ? Number(this.value.duration_s) : 30;
    const m = Math.max(1, (this.value.features || []).length);
    const n = 300;
    const series = Array.from({ length: m }, (_, i) => Array.from({ length: n + 1 }, (_, k) => targetValue(this.value.target, (duration * k) / n, i)));
    let lo = Math.min(0, ...series.flat());
    let hi = Math.max(0, ...series.flat());
    if (!Number.isFinite(lo) || !Number.isFinite(hi)) return;
    if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
    const x = (t) => pad.l + ((w - pad.l - pad.r) * t) / duration;
    const y = (v) => pad.t + ((h - pad.t - pad.b) * (hi - v)) / (hi - lo);
    ctx.strokeStyle = "#c7d0da"; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.moveTo(pad.l, y(0)); ctx.lineTo(w - pad.r, y(0)); ctx.stroke();
    ctx.fillStyle = "#5d6b7a"; ctx.font = "11px sans-serif";
    ctx.fillText(`${Number(hi.toPrecision(3))}`, 2, pad.t + 8);
    ctx.fillText(`${Number(lo.toPrecision(3))}`, 2, h - pad.b);
    ctx.fillText("0", pad.l - 2, h - 6);
    ctx.fillText(`${Number(duration.toPrecision(4))} s`, w - 40, h - 6);
    const colours = ["#1f6fb2", "#d62728"];
    series.forEach((values, i) => {
      ctx.strokeStyle = colours[i % colours.length]; ctx.lineWidth = 1.6;
      ctx.beginPath();
      values.forEach((v, k) => { const px = x((duration * k) / n); if (k) ctx.lineTo(px, y(v)); else ctx.moveTo(px, y(v)); });
      ctx.stroke();
    });
    canvas.dataset.points = JSON.stringify(series.map((s) => [s[0], s[Math.floor(n / 4)], s[Math.floor(n / 2)]]));
  }

  // ------------------------------------------------------------------ checking
  /** After an edit: redraw the preview, tell the page, and have the server check the form. */
  changed(rerendered = true) {
    if (!rerendered) this.showErrors();
    this.drawPreview();
    if (this.hooks.onChange) this.hooks.onChange(this.value);
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.check(), CHECK_DELAY_MS);
  }

  /** Have the server validate the current value now; resolves once its messages are shown. */
  check() {
    clearTimeout(this.timer);
    const seq = ++this.seq;
    const value = clone(this.value);
    this.checked = this.hooks.check(value).then((errors) => {
      if (seq !== this.seq) return;
      this.serverErrors = [];
      this.generalErrors = [];
      for (const e of errors) {
        const path = this.locToPath(e.loc || []);
        if (path) this.serverErrors.push({ path, msg: e.msg });
        else this.generalErrors.push(e.msg);
      }
      this.showErrors();
    }).catch(() => { /* the server is unreachable: the start says so */ });
    return this.checked;
  }

  /** The rendered field a 422 entry's loc names (its longest known prefix), or null. */
  locToPath(loc) {
    const path = [];
    let node = this.value;
    for (const part of loc.filter((p) => !["body", "config", "overrides"].includes(p))) {
      if (node !== null && typeof node === "object" && part in node) {
        path.push(part);
        node = node[part];
      } // else: a union's tag ("sine") or a model-level name: skipped
    }
    for (let k = path.length; k > 0; k--) {
      if (this.root.querySelector(`[data-path="${CSS.escape(pathKey(path.slice(0, k)))}"]`)) return path.slice(0, k);
    }
    return null;
  }

  /** The key of the rendered box that shows a path's message (its longest rendered prefix). */
  boxKey(key) {
    const parts = key.split(".");
    for (let k = parts.length; k > 0; k--) {
      const prefix = parts.slice(0, k).join(".");
      if (this.root.querySelector(`[data-path="${CSS.escape(prefix)}"]`)) return prefix;
    }
    return key;
  }

  /** Every message: the typed-text ones and the server's, each under its field. */
  showErrors() {
    const byPath = new Map();
    const add = (key, msg) => byPath.set(key, [...(byPath.get(key) || []), msg]);
    for (const [key, msg] of this.clientErrors) add(this.boxKey(key), msg);
    for (const { path, msg } of this.serverErrors) {
      const key = pathKey(path);
      if (!this.clientErrors.has(key)) add(key, msg);
    }
    for (const box of this.root.querySelectorAll("[data-path]")) {
      const out = box.querySelector(":scope > .field-error");
      if (!out) continue;
      const msgs = byPath.get(box.dataset.path) || [];
      out.textContent = msgs.map((m) => humanMessage(m, box.dataset.path.split(".").pop())).join("; ");
      box.classList.toggle("invalid", msgs.length > 0);
    }
  }

  /** Every current problem as "field: message" (what Start reports). */
  problems() {
    const out = [];
    for (const [key, msg] of this.clientErrors) out.push(`${key}: ${msg}`);
    for (const { path, msg } of this.serverErrors) {
      const key = pathKey(path);
      if (!this.clientErrors.has(key)) out.push(`${key}: ${humanMessage(msg, String(path[path.length - 1]))}`);
    }
    return [...out, ...this.generalErrors.map((m) => humanMessage(m))];
  }
}
