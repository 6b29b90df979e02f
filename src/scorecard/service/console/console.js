// Scorecard curator console. Plain browser JavaScript, no build step, no framework.
//
// Rules kept throughout: every string that comes from the service is put on the page as text
// (textContent, text nodes, attribute values), never parsed as HTML; the API key lives in this
// tab's sessionStorage and travels only in the Authorization header; nothing is loaded but the
// page of entries on screen.
"use strict";

const KEY_STORE = "scorecard.console.key";
const ROLE_RANK = { agent: 0, curator: 1, admin: 2 };
const SVG_NS = "http://www.w3.org/2000/svg";
const SCENE_VERSIONS = [1, 2];  // version 2 adds doors, glass and site_pose
const NEIGHBOURS = 6;

const state = {
  key: null,          // the API key, or "" for a service without keys
  who: null,          // {name, role}
  buffers: [],
  buffer: null,       // name of the open buffer
  stats: null,
  filters: {},
  cursors: [null],    // `after` of each page seen so far; the last one is the current page
  next: null,         // next_cursor of the current page
  rows: [],           // entries of the current page
  current: -1,        // index in rows of the open entry
  entry: null,        // the open entry (may come from outside the page)
  selected: new Set(),
};

// -- small DOM helpers (text only) ------------------------------------------------------------

const $ = (id) => document.getElementById(id);

function el(tag, attrs, ...children) {
  const node = document.createElement(tag);
  setAttrs(node, attrs);
  for (const child of children) append(node, child);
  return node;
}

function svg(tag, attrs, ...children) {
  const node = document.createElementNS(SVG_NS, tag);
  setAttrs(node, attrs);
  for (const child of children) append(node, child);
  return node;
}

function setAttrs(node, attrs) {
  for (const [name, value] of Object.entries(attrs || {})) {
    if (value === null || value === undefined || value === false) continue;
    if (name.startsWith("on")) throw new Error("no inline handlers");  // listeners only
    node.setAttribute(name, value === true ? "" : String(value));
  }
}

function append(node, ...children) {
  for (const child of children) {
    if (child === null || child === undefined || child === false) continue;
    if (Array.isArray(child)) { append(node, ...child); continue; }
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
}

function clear(node) { while (node.firstChild) node.removeChild(node.firstChild); }

const fmt = (x, digits = 3) => (x === null || x === undefined || Number.isNaN(x) ? "–" : Number(x).toFixed(digits));
const signed = (x, digits = 3) => (x === null || x === undefined ? "–" : (x >= 0 ? "+" : "") + Number(x).toFixed(digits));
const time = (t) => new Date(t * 1000).toLocaleString();
const allows = (role) => state.who && ROLE_RANK[state.who.role] >= ROLE_RANK[role];
const sceneOf = (entry) => (entry && entry.meta && typeof entry.meta.scene === "object" ? entry.meta.scene : null);

// -- the service --------------------------------------------------------------------------------

class ApiError extends Error {
  constructor(status, code, message, field) {
    super(message);
    this.status = status; this.code = code; this.field = field;
  }
}

async function api(method, path, body, params) {
  const headers = { Accept: "application/json" };
  if (state.key) headers.Authorization = "Bearer " + state.key;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let url = path;
  if (params) {
    const query = new URLSearchParams();
    for (const [k, v] of Object.entries(params)) if (v !== null && v !== undefined && v !== "") query.set(k, v);
    const text = query.toString();
    if (text) url += "?" + text;
  }
  const response = await fetch(url, {
    method, headers, body: body === undefined ? undefined : JSON.stringify(body),
    credentials: "omit", cache: "no-store", referrerPolicy: "no-referrer",
  });
  if (response.status === 204) return null;
  let data = null;
  try { data = await response.json(); } catch (_) { data = null; }
  if (!response.ok) {
    const err = (data && data.error) || {};
    const error = new ApiError(response.status, err.code || "error", err.message || response.statusText, err.field);
    if (response.status === 401 && state.who) signOut("The service no longer accepts this key: " + error.message);
    throw error;
  }
  return data;
}

const bufferPath = (suffix = "") => "/v1/buffers/" + encodeURIComponent(state.buffer) + suffix;

// -- sign-in --------------------------------------------------------------------------------------

async function start() {
  bindStatic();
  const saved = sessionStorage.getItem(KEY_STORE);
  if (saved !== null) {
    state.key = saved;
    try { await enter(); return; } catch (e) { sessionStorage.removeItem(KEY_STORE); state.key = null; }
  }
  // A service without keys (loopback only) answers without one.
  try { state.key = ""; await enter(); } catch (e) { state.key = null; showLogin(""); }
}

async function enter() {
  state.who = await api("GET", "/v1/whoami");
  if (state.key) sessionStorage.setItem(KEY_STORE, state.key);
  $("login").hidden = true;
  $("app").hidden = false;
  $("who").hidden = false;
  $("who-name").textContent = state.who.name;
  $("who-role").textContent = state.who.role;
  $("who-role").dataset.role = state.who.role;
  $("logout").hidden = !state.key;
  showRoleNotice();
  await loadBuffers();
}

function showLogin(message) {
  $("app").hidden = true;
  $("who").hidden = true;
  $("login").hidden = false;
  $("login-error").textContent = message || "";
  $("key").value = "";
  $("key").focus();
}

function signOut(message) {
  sessionStorage.removeItem(KEY_STORE);
  Object.assign(state, { key: null, who: null, buffer: null, rows: [], entry: null, current: -1 });
  state.selected.clear();
  showLogin(message);
}

function showRoleNotice() {
  const notice = $("notice");
  const cannot = [];
  if (!allows("curator")) cannot.push("view entries", "relabel", "delete");
  if (!cannot.length) { notice.hidden = true; return; }
  clear(notice);
  append(notice, el("strong", {}, "Read-only key. "),
    `Key “${state.who.name}” has role ${state.who.role}: it can see the buffers and their statistics, ` +
    `but it cannot ${cannot.join(", ")}; those need the curator role.`);
  notice.hidden = false;
  for (const id of ["bulk-relabel", "bulk-delete"]) $(id).title = "needs the curator role";
}

// -- buffers and statistics -----------------------------------------------------------------------

async function loadBuffers() {
  const data = await api("GET", "/v1/buffers");
  state.buffers = data.buffers;
  const list = $("buffers");
  clear(list);
  if (!state.buffers.length) append(list, el("li", { class: "empty" }, "No buffers yet."));
  for (const b of state.buffers) {
    const button = el("button", { type: "button", class: "buffer", "data-name": b.name },
      el("span", { class: "name" }, b.name), el("span", { class: "fill" }, `${b.size} / ${b.capacity}`),
      meter(b.size / b.capacity));
    button.addEventListener("click", () => openBuffer(b.name));
    append(list, el("li", {}, button));
  }
  if (!state.buffer && state.buffers.length) await openBuffer(state.buffers[0].name);
}

function meter(fraction) {
  const bar = el("span", { class: "meter" }, el("span", { class: "meter-fill" }));
  bar.firstChild.style.width = `${Math.max(0, Math.min(1, fraction)) * 100}%`;
  return bar;
}

async function openBuffer(name) {
  state.buffer = name;
  state.selected.clear();
  for (const b of document.querySelectorAll("#buffers .buffer")) b.classList.toggle("active", b.dataset.name === name);
  await refreshStats();
  state.filters = readFilters();
  state.cursors = [null];
  state.entry = null;
  renderDetail();
  if (allows("curator")) await loadPage();
  else renderRows();
}

async function refreshStats() {
  state.stats = await api("GET", bufferPath());
  renderStats();
}

function renderStats() {
  const s = state.stats;
  const box = $("stats");
  clear(box);
  if (!s) return;
  const fifo = s.size ? `oldest #${s.oldest_id} · newest #${s.newest_id}` : "empty";
  append(box,
    el("h2", {}, s.name),
    el("div", { class: "fillrow" }, meter(s.size / s.capacity),
      el("span", {}, `${s.size} of ${s.capacity} (${Math.round((100 * s.size) / s.capacity)}%)`)),
    el("dl", { class: "facts" },
      fact("FIFO", fifo),
      fact("next eviction", s.size >= s.capacity ? `#${s.oldest_id} at the next store` : `none until full`),
      fact("key dim / actions", `${s.dim} / ${s.num_actions}`),
      fact("inserted", s.inserted_total), fact("evicted", s.evicted_total),
      fact("relabelled", s.relabeled_total), fact("queries", s.queries_total)),
    el("h3", {}, "q histogram"), histogram(s.q_histogram),
    el("h3", {}, "by source"), counts(s.by_source, "source"),
    el("h3", {}, "by agent"), counts(s.by_agent, "agent_id"));
}

function fact(name, value) { return [el("dt", {}, name), el("dd", {}, String(value))]; }

function histogram(h) {
  const w = 240, hgt = 80, n = h.counts.length, max = Math.max(1, ...h.counts);
  const chart = svg("svg", { viewBox: `0 0 ${w} ${hgt + 16}`, class: "histogram", role: "img",
    "aria-label": "q histogram" });
  h.counts.forEach((c, i) => {
    const bw = w / n, bh = (c / max) * hgt;
    const mid = (h.edges[i] + h.edges[i + 1]) / 2;
    append(chart, svg("rect", { x: i * bw + 1, y: hgt - bh, width: bw - 2, height: Math.max(bh, 0.5),
      class: mid < 0 ? "neg" : "pos" }, svg("title", {}, `[${h.edges[i]}, ${h.edges[i + 1]}): ${c}`)));
  });
  for (const [x, label] of [[0, "-1"], [w / 2, "0"], [w, "+1"]]) {
    append(chart, svg("text", { x, y: hgt + 13, "text-anchor": x === 0 ? "start" : x === w ? "end" : "middle" }, label));
  }
  return chart;
}

function counts(map, filter) {
  const items = Object.entries(map || {}).sort((a, b) => b[1] - a[1]);
  if (!items.length) return el("p", { class: "muted" }, "none");
  const list = el("ul", { class: "counts" });
  for (const [name, count] of items.slice(0, 12)) {
    const button = el("button", { type: "button", class: "link", title: `filter by ${filter}` }, name);
    button.addEventListener("click", () => { setFilter(filter, name); });
    append(list, el("li", {}, button, el("span", { class: "count" }, String(count))));
  }
  if (items.length > 12) append(list, el("li", { class: "muted" }, `… ${items.length - 12} more`));
  return list;
}

// -- the page of entries --------------------------------------------------------------------------

function readFilters() {
  const form = $("filters");
  const out = {};
  for (const name of ["source", "agent_id", "episode_id", "q_min", "q_max"]) {
    const value = form.elements[name].value.trim();
    if (value !== "") out[name] = value;
  }
  out.limit = form.elements.limit.value;
  return out;
}

function setFilter(name, value) {
  $("filters").elements[name].value = value;
  applyFilters();
}

async function applyFilters() {
  state.filters = readFilters();
  state.cursors = [null];
  await loadPage();
}

async function loadPage(select = 0) {
  if (!state.buffer || !allows("curator")) return;
  const after = state.cursors[state.cursors.length - 1];
  try {
    const page = await api("GET", bufferPath("/entries"), undefined, { ...state.filters, after });
    state.rows = page.entries;
    state.next = page.next_cursor;
    setError("");
  } catch (e) {
    state.rows = []; state.next = null;
    setError(e.field ? `${e.message} (${e.field})` : e.message);
  }
  renderRows();
  if (state.rows.length) openRow(select < 0 ? state.rows.length - 1 : Math.min(select, state.rows.length - 1));
}

function setError(message) {
  $("page-info").classList.toggle("error", Boolean(message));
  if (message) $("page-info").textContent = message;
}

function renderRows() {
  const body = $("entries").tBodies[0];
  clear(body);
  if (!allows("curator")) {
    append(body, el("tr", {}, el("td", { colspan: 10, class: "muted" }, "Entries need the curator role.")));
  } else if (!state.rows.length) {
    append(body, el("tr", {}, el("td", { colspan: 10, class: "muted" }, "No entries match.")));
  }
  state.rows.forEach((entry, i) => {
    const scene = sceneOf(entry);
    const event = scene && scene.outcome ? scene.outcome.event : "";
    const box = el("input", { type: "checkbox", "aria-label": `select entry ${entry.id}` });
    box.checked = state.selected.has(entry.id);
    box.addEventListener("click", (ev) => { ev.stopPropagation(); toggleSelect(entry.id, box.checked); });
    const row = el("tr", { "data-id": entry.id, tabindex: -1 },
      el("td", {}, box),
      el("td", { class: "num" }, String(entry.id)),
      el("td", { class: "num" }, qCell(entry.q)),
      el("td", { class: "num" }, String(entry.action)),
      el("td", {}, entry.source),
      el("td", {}, entry.agent_id || ""),
      el("td", { class: "clip" }, entry.episode_id || ""),
      el("td", { class: "num" }, entry.step === null ? "" : String(entry.step)),
      el("td", {}, event && event !== "none" ? el("span", { class: "event", "data-event": event }, event.replace("_", " ")) : ""),
      el("td", { class: "num" }, entry.history.length ? String(entry.history.length) : ""));
    row.addEventListener("click", () => openRow(i));
    append(body, row);
  });
  const page = state.cursors.length;
  if (!$("page-info").classList.contains("error")) {
    $("page-info").textContent = state.rows.length
      ? `page ${page} · #${state.rows[0].id}–#${state.rows[state.rows.length - 1].id}` : `page ${page}`;
  }
  $("prev").disabled = state.cursors.length <= 1;
  $("next").disabled = state.next === null || state.next === undefined;
  $("select-page").checked = state.rows.length > 0 && state.rows.every((r) => state.selected.has(r.id));
  markCurrent();
  renderBulk();
}

function qCell(q) {
  const bar = el("span", { class: "qbar" }, el("span", { class: q < 0 ? "qneg" : "qpos" }));
  bar.firstChild.style.width = `${Math.abs(q) * 50}%`;
  bar.firstChild.style.marginLeft = q < 0 ? `${50 - Math.abs(q) * 50}%` : "50%";
  return [el("span", { class: "qval" }, signed(q, 2)), bar];
}

function markCurrent() {
  const rows = $("entries").tBodies[0].rows;
  for (const row of rows) {
    row.classList.toggle("current", state.entry !== null && Number(row.dataset.id) === state.entry.id);
    row.classList.toggle("selected", state.selected.has(Number(row.dataset.id)));
  }
}

function openRow(i) {
  if (i < 0 || i >= state.rows.length) return;
  state.current = i;
  showEntry(state.rows[i]);
  const row = $("entries").tBodies[0].rows[i];
  if (row) row.scrollIntoView({ block: "nearest" });
}

async function openById(id) {
  try {
    const entry = await api("GET", bufferPath(`/entries/${id}`));
    state.current = state.rows.findIndex((r) => r.id === entry.id);
    showEntry(entry);
  } catch (e) {
    setError(e.message);
  }
}

async function nextPage() {
  if (state.next === null || state.next === undefined) return;
  state.cursors.push(state.next);
  await loadPage(0);
}

async function prevPage(selectLast = false) {
  if (state.cursors.length <= 1) return;
  state.cursors.pop();
  await loadPage(selectLast ? -1 : 0);
}

function move(step) {
  if (!state.rows.length) return;
  const i = state.current + step;
  if (i >= state.rows.length) { nextPage(); return; }
  if (i < 0) { prevPage(true); return; }
  openRow(i);
}

// -- selection and bulk changes -------------------------------------------------------------------

function toggleSelect(id, on) {
  if (on) state.selected.add(id); else state.selected.delete(id);
  markCurrent();
  renderBulk();
}

function renderBulk() {
  const n = state.selected.size;
  $("sel-count").textContent = `${n} selected`;
  const can = allows("curator");
  $("bulk-relabel").disabled = !n || !can;
  $("bulk-delete").disabled = !n || !can;
  $("bulk-delete").textContent = "Delete selected";
  delete $("bulk-delete").dataset.armed;
}

async function bulkRelabel() {
  const q = Number($("bulk-q").value);
  const reason = $("bulk-reason").value.trim();
  if (!Number.isFinite(q) || q < -1 || q > 1) { audit("error", "bulk relabel: q must be in [-1, 1]"); return; }
  for (const id of [...state.selected].sort((a, b) => a - b)) await relabel(id, q, reason);
  state.selected.clear();
  renderRows();
  await refreshStats();
}

async function bulkDelete() {
  const button = $("bulk-delete");
  if (!button.dataset.armed) {  // a second click confirms: no modal dialog to get in the way
    button.dataset.armed = "1";
    button.textContent = `Confirm: delete ${state.selected.size}`;
    return;
  }
  for (const id of [...state.selected].sort((a, b) => a - b)) await removeEntry(id);
  state.selected.clear();
  await afterDelete();
}

async function relabel(id, q, reason) {
  try {
    const entry = await api("PATCH", bufferPath(`/entries/${id}`), { q, reason });
    const last = entry.history[entry.history.length - 1];
    audit("relabel", `#${id}: q ${signed(last.old_q, 3)} → ${signed(last.new_q, 3)} by ${last.who}` +
      (last.reason ? ` — ${last.reason}` : ""));
    const i = state.rows.findIndex((r) => r.id === id);
    if (i >= 0) state.rows[i] = entry;
    if (state.entry && state.entry.id === id) showEntry(entry);
    return entry;
  } catch (e) {
    audit("error", `relabel #${id} refused: ${e.message}`);
    return null;
  }
}

async function removeEntry(id) {
  try {
    await api("DELETE", bufferPath(`/entries/${id}`));
    audit("delete", `#${id} deleted by ${state.who.name}`);
    state.rows = state.rows.filter((r) => r.id !== id);
    if (state.entry && state.entry.id === id) state.entry = null;
    return true;
  } catch (e) {
    audit("error", `delete #${id} refused: ${e.message}`);
    return false;
  }
}

async function afterDelete() {
  const keep = Math.max(0, state.current);
  await refreshStats();
  await loadPage(keep);
  if (!state.rows.length) { state.entry = null; renderDetail(); }
}

function audit(kind, text) {
  const stamp = new Date().toLocaleTimeString();
  const item = el("li", { class: `audit-${kind}` }, el("time", {}, stamp), " ", text);
  $("audit-log").prepend(item);
}

// -- one entry --------------------------------------------------------------------------------------

function showEntry(entry) {
  state.entry = entry;
  markCurrent();
  renderDetail();
  loadNeighbours(entry);
}

function renderDetail() {
  const box = $("detail");
  clear(box);
  const entry = state.entry;
  if (!entry) { append(box, el("p", { class: "empty" }, "Pick an entry.")); return; }
  const scene = sceneOf(entry);
  const outcome = scene && scene.outcome ? scene.outcome : {};
  const stats = state.stats;
  const ahead = stats && stats.oldest_id !== null
    ? stats.capacity - stats.size + (entry.id - stats.oldest_id) + 1 : null;
  const { scene: _drop, ...otherMeta } = entry.meta || {};

  append(box,
    el("h2", {}, `Entry #${entry.id}`, " ",
      outcome.event ? el("span", { class: "event", "data-event": outcome.event },
        outcome.event === "none" ? "no event at t_n" : outcome.event.replace("_", " ")) : ""),
    el("div", { class: "scene-wrap" }, drawScene(scene)),
    el("div", { class: "columns" },
      el("dl", { class: "facts" },
        fact("q (label)", signed(entry.q)),
        fact("V at t_n", fmt(outcome.value)),
        fact("A at t_n", signed(outcome.advantage)),
        fact("label when stored", outcome.q === undefined ? "–" : signed(outcome.q)),
        fact("advantage (stored)", entry.advantage === null ? "–" : signed(entry.advantage)),
        fact("action", actionText(entry, scene)),
        fact("episode success", outcome.success === undefined ? "–" : outcome.success ? "yes" : "no"),
        fact("reward at t_n", fmt(outcome.reward))),
      el("dl", { class: "facts" },
        fact("source", entry.source),
        fact("agent", entry.agent_id || "–"),
        fact("episode", entry.episode_id || "–"),
        fact("t_n (label step)", entry.step === null ? "–" : entry.step),
        fact("scene step", scene && scene.step !== undefined ? scene.step : "–"),
        fact("map", scene && scene.map ? scene.map : "–"),
        fact("sim episode", scene && scene.episode ? scene.episode : "–"),
        fact("map position", entry.position ? `(${fmt(entry.position[0], 2)}, ${fmt(entry.position[1], 2)}) m` : "–"),
        fact("site pose", poseText(scene && scene.site_pose)),
        fact("stored", time(entry.created_at)),
        fact("FIFO", ahead === null ? "–" : `≈ ${ahead} more stores until evicted`))),
    relabelForm(entry),
    el("h3", {}, "Relabel history"), historyTable(entry),
    el("h3", {}, "Nearest neighbours in the buffer"),
    el("div", { id: "neighbours", class: "neighbours" }, el("p", { class: "muted" }, "…")),
    Object.keys(otherMeta).length ? [el("h3", {}, "Other meta"),
      el("pre", { class: "meta" }, JSON.stringify(otherMeta, null, 2))] : null);
}

function actionText(entry, scene) {
  const a = scene && scene.action ? scene.action : null;
  if (!a || a.v === undefined) return String(entry.action);
  return `${entry.action}  (v ${fmt(a.v, 2)} m/s, ω ${signed(a.omega, 2)} rad/s)`;
}

function relabelForm(entry) {
  const can = allows("curator");
  const q = el("input", { id: "relabel-q", type: "number", min: -1, max: 1, step: 0.05, value: entry.q.toFixed(2),
    disabled: !can, "aria-label": "new q" });
  const reason = el("input", { id: "relabel-reason", type: "text", placeholder: "reason (kept in the history)",
    disabled: !can, "aria-label": "reason" });
  const submit = el("button", { id: "relabel-submit", type: "submit", disabled: !can }, "Relabel");
  const del = el("button", { id: "delete-entry", type: "button", class: "danger", disabled: !can }, "Delete");
  const form = el("form", { class: "relabel", id: "relabel-form" },
    el("label", {}, "q ", q), el("label", { class: "grow" }, reason), submit, del);
  if (!can) append(form, el("p", { class: "muted" }, "Relabelling and deleting need the curator role."));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const value = Number(q.value);
    if (!Number.isFinite(value) || value < -1 || value > 1) { audit("error", "q must be in [-1, 1]"); return; }
    await relabel(entry.id, value, reason.value.trim());
    renderRows();
    await refreshStats();
  });
  del.addEventListener("click", async () => {
    if (!del.dataset.armed) { del.dataset.armed = "1"; del.textContent = "Confirm delete"; return; }
    if (await removeEntry(entry.id)) await afterDelete();
  });
  return form;
}

function historyTable(entry) {
  if (!entry.history.length) return el("p", { class: "muted" }, "Never relabelled.");
  const body = el("tbody", {});
  for (const h of entry.history) {
    append(body, el("tr", {}, el("td", {}, time(h.at)), el("td", {}, h.who),
      el("td", { class: "num" }, `${signed(h.old_q)} → ${signed(h.new_q)}`), el("td", { class: "reason" }, h.reason)));
  }
  return el("table", { class: "history" },
    el("thead", {}, el("tr", {}, el("th", {}, "when"), el("th", {}, "who"), el("th", {}, "q"), el("th", {}, "reason"))),
    body);
}

async function loadNeighbours(entry) {
  const token = entry.id;
  let result;
  try {
    const data = await api("POST", bufferPath("/query"), { queries: [entry.key], k: NEIGHBOURS + 1 });
    result = data.results[0];
  } catch (e) {
    result = { error: e.message };
  }
  const box = $("neighbours");
  if (!box || !state.entry || state.entry.id !== token) return;  // the curator moved on
  clear(box);
  if (result.error) { append(box, el("p", { class: "error" }, result.error)); return; }
  const body = el("tbody", {});
  result.ids.forEach((id, j) => {
    if (id === entry.id) return;
    const link = el("button", { type: "button", class: "link" }, `#${id}`);
    link.addEventListener("click", () => openById(id));
    append(body, el("tr", {}, el("td", {}, link), el("td", { class: "num" }, fmt(result.similarities[j])),
      el("td", { class: "num" }, fmt(result.weights[j])), el("td", { class: "num" }, String(result.actions[j])),
      el("td", { class: "num" }, signed(result.q[j], 2))));
  });
  append(box, el("table", { class: "neighbours-table" },
    el("thead", {}, el("tr", {}, el("th", {}, "entry"), el("th", {}, "cosine"), el("th", {}, "α"),
      el("th", {}, "action"), el("th", {}, "q"))), body),
  el("p", { class: "muted" }, "The service's top-K query with this entry's key (α: softmax weights; the service does not count retrievals per entry)."));
}

// -- the scene, top-down ----------------------------------------------------------------------------
// Robot frame: x ahead, y left (metres). Drawn with ahead = up: an SVG point is (-y, -x).

const sx = (p) => -p.y;
const sy = (p) => -p.x;
const n3 = (v) => Number(v).toFixed(3);

function drawScene(scene) {
  if (!scene) return el("p", { class: "muted scene-none" }, "No scene snapshot with this entry (meta.scene).");
  if (!SCENE_VERSIONS.includes(scene.version)) {
    return el("p", { class: "muted scene-none" },
      `Scene version ${scene.version}: this console draws versions ${SCENE_VERSIONS.join(" and ")}.`);
  }
  const people = Array.isArray(scene.people) ? scene.people : [];
  const goal = scene.goal || null;
  // Fit the people (and a near goal); farther things are clipped, a far goal sits on the edge.
  let reach = 3;
  for (const p of people) reach = Math.max(reach, Math.hypot(p.x, p.y) + 0.8);
  if (goal) reach = Math.max(reach, Math.min(Math.hypot(goal.x, goal.y) + 0.6, 5));
  const R = Math.min(6, Math.ceil(reach));
  const root = svg("svg", { viewBox: `${-R} ${-R} ${2 * R} ${2 * R}`, class: "scene", role: "img",
    "aria-label": "scene at the entry's step, robot frame, ahead is up", "data-extent": R });
  append(root, svg("defs", {},
    marker("arrow-person", "person-arrow"), marker("arrow-action", "action-arrow")));
  for (let r = 1; r <= R; r += 1) {
    append(root, svg("circle", { cx: 0, cy: 0, r, class: "ring" }));
    append(root, svg("text", { x: 0.05, y: -r + 0.28, class: "ring-label" }, `${r} m`));
  }
  if (scene.lidar && Array.isArray(scene.lidar.ranges)) append(root, drawLidar(scene.lidar));
  for (const w of Array.isArray(scene.walls) ? scene.walls : []) {
    append(root, svg("line", { x1: n3(-w.y0), y1: n3(-w.x0), x2: n3(-w.y1), y2: n3(-w.x1), class: "scene-wall" }));
  }
  const glass = Array.isArray(scene.glass) ? scene.glass : [];
  glass.forEach((g, i) => append(root, svg("line", { x1: n3(-g.y0), y1: n3(-g.x0), x2: n3(-g.y1), y2: n3(-g.x1),
    class: "scene-glass", "data-index": i }, svg("title", {}, "glass wall (the LiDAR does not see it)"))));
  const doors = Array.isArray(scene.doors) ? scene.doors : [];
  doors.forEach((d, i) => append(root, drawDoor(d, i)));
  people.forEach((p, i) => {
    const r = p.radius || 0.25;
    append(root, svg("circle", { cx: n3(sx(p)), cy: n3(sy(p)), r: n3(r), class: "scene-person", "data-index": i },
      svg("title", {}, `person ${i}: (${fmt(p.x, 2)}, ${fmt(p.y, 2)}) m, ${fmt(Math.hypot(p.vx || 0, p.vy || 0), 2)} m/s`)));
    const speed = Math.hypot(p.vx || 0, p.vy || 0);
    if (speed > 0.02) {
      const end = { x: p.x + (p.vx || 0), y: p.y + (p.vy || 0) };
      append(root, svg("line", { x1: n3(sx(p)), y1: n3(sy(p)), x2: n3(sx(end)), y2: n3(sy(end)),
        class: "scene-velocity", "marker-end": "url(#arrow-person)", "data-index": i }));
    }
  });
  if (goal) append(root, drawGoal(goal, R));
  const robot = scene.robot || {};
  const rr = robot.radius || 0.3;
  const rp = { x: robot.x || 0, y: robot.y || 0 };
  const heading = robot.heading || 0;
  if (scene.action && scene.action.v !== undefined) append(root, drawAction(rp, heading, scene.action));
  const nose = { x: rp.x + Math.cos(heading) * rr * 1.5, y: rp.y + Math.sin(heading) * rr * 1.5 };
  append(root,
    svg("circle", { cx: n3(sx(rp)), cy: n3(sy(rp)), r: n3(rr), class: "scene-robot" },
      svg("title", {}, `robot: v ${fmt(robot.v, 2)} m/s, ω ${fmt(robot.omega, 2)} rad/s`)),
    svg("line", { x1: n3(sx(rp)), y1: n3(sy(rp)), x2: n3(sx(nose)), y2: n3(sy(nose)), class: "scene-heading" }));
  const legend = el("ul", { class: "legend" },
    el("li", { class: "lg-robot" }, "robot"), el("li", { class: "lg-goal" }, "goal"),
    el("li", { class: "lg-person" }, `people (${people.length}), arrow: 1 s`),
    el("li", { class: "lg-lidar" }, "LiDAR"), el("li", { class: "lg-action" }, "action taken, 1 s ahead"),
    doors.length ? el("li", { class: "lg-door" }, `doors (${doors.length})`) : null,
    doors.some((d) => d.active === true) ? el("li", { class: "lg-door-active" }, "active door") : null,
    glass.length ? el("li", { class: "lg-glass" }, "glass") : null);
  return [root, legend];
}

function drawDoor(door, i) {
  // A doorway: a dashed gap between two jambs; an active one (releasing people) in the warning colour.
  const active = door.active === true;
  const known = door.active === true || door.active === false;
  const a = { x: door.x0, y: door.y0 }, b = { x: door.x1, y: door.y1 };
  const g = svg("g", { class: active ? "scene-door active" : "scene-door", "data-index": i,
    "data-active": known ? String(door.active) : "unknown" },
    svg("title", {}, `door ${i}: ${active ? "active" : known ? "inactive" : "state not known"}`));
  append(g,
    svg("line", { x1: n3(sx(a)), y1: n3(sy(a)), x2: n3(sx(b)), y2: n3(sy(b)), class: "door-gap" }),
    svg("circle", { cx: n3(sx(a)), cy: n3(sy(a)), r: 0.07, class: "door-jamb" }),
    svg("circle", { cx: n3(sx(b)), cy: n3(sy(b)), r: 0.07, class: "door-jamb" }));
  return g;
}

function poseText(pose) {
  if (!pose) return "–";
  return `(${fmt(pose.x, 2)}, ${fmt(pose.y, 2)}) m, ${fmt(((pose.heading || 0) * 180) / Math.PI, 0)}°`;
}

function marker(id, cls) {
  return svg("marker", { id, viewBox: "0 0 10 10", refX: 8, refY: 5, markerWidth: 5, markerHeight: 5,
    orient: "auto-start-reverse", class: cls }, svg("path", { d: "M 0 0 L 10 5 L 0 10 z" }));
}

function drawLidar(lidar) {
  const group = svg("g", { class: "scene-lidar" });
  const points = [];
  const hits = [];
  lidar.ranges.forEach((r, i) => {
    const a = lidar.angle_min + i * lidar.angle_increment;
    const p = { x: r * Math.cos(a), y: r * Math.sin(a) };
    points.push(`${n3(sx(p))},${n3(sy(p))}`);
    if (r < lidar.range_max * 0.999) hits.push(p);
  });
  append(group, svg("polygon", { points: points.join(" "), class: "lidar-free" }));
  for (const p of hits) append(group, svg("circle", { cx: n3(sx(p)), cy: n3(sy(p)), r: 0.05, class: "scene-lidar-hit" }));
  return group;
}

function drawGoal(goal, R) {
  const d = Math.hypot(goal.x, goal.y);
  const inside = d <= R - 0.3;
  const shown = inside ? goal : { x: (goal.x / d) * (R - 0.3), y: (goal.y / d) * (R - 0.3) };
  const g = svg("g", { class: inside ? "scene-goal" : "scene-goal off-view" });
  if (!inside) append(g, svg("line", { x1: 0, y1: 0, x2: n3(sx(shown)), y2: n3(sy(shown)), class: "goal-ray" }));
  append(g, svg("circle", { cx: n3(sx(shown)), cy: n3(sy(shown)), r: 0.22, class: "goal-mark",
    "data-x": goal.x, "data-y": goal.y }, svg("title", {}, `goal: ${fmt(d, 2)} m`)));
  const right = sx(shown) > R / 3;  // keep the label inside the view
  append(g, svg("text", { x: n3(sx(shown) + (right ? -0.3 : 0.3)), y: n3(sy(shown) - 0.25), class: "goal-label",
    "text-anchor": right ? "end" : "start" }, inside ? "goal" : `goal ${fmt(d, 1)} m`));
  return g;
}

function drawAction(start, heading, action) {
  // The unicycle path the command would drive for one second.
  const pts = [];
  const v = action.v || 0, w = action.omega || 0;
  for (let i = 0; i <= 12; i += 1) {
    const t = i / 12;
    const th = heading + w * t;
    const x = Math.abs(w) < 1e-6 ? v * t * Math.cos(heading) : (v / w) * (Math.sin(th) - Math.sin(heading));
    const y = Math.abs(w) < 1e-6 ? v * t * Math.sin(heading) : (v / w) * (Math.cos(heading) - Math.cos(th));
    const p = { x: start.x + x, y: start.y + y };
    pts.push(`${n3(sx(p))},${n3(sy(p))}`);
  }
  if (v < 1e-6) {  // turning on the spot or standing: a ring says so
    return svg("circle", { cx: n3(sx(start)), cy: n3(sy(start)), r: 0.45, class: "scene-action still" },
      svg("title", {}, `action ${action.index}: ω ${fmt(w, 2)} rad/s`));
  }
  return svg("polyline", { points: pts.join(" "), class: "scene-action", "marker-end": "url(#arrow-action)" },
    svg("title", {}, `action ${action.index}: v ${fmt(v, 2)} m/s, ω ${fmt(w, 2)} rad/s`));
}

// -- wiring -------------------------------------------------------------------------------------------

function bindStatic() {
  $("login-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    state.key = $("key").value.trim();
    try { await enter(); } catch (e) {
      state.key = null;
      showLogin(e.status === 401 ? "The service does not know this key." : e.message);
    }
  });
  $("logout").addEventListener("click", () => signOut(""));
  $("filters").addEventListener("submit", (ev) => { ev.preventDefault(); applyFilters(); });
  $("filters").addEventListener("reset", () => { setTimeout(applyFilters, 0); });
  $("prev").addEventListener("click", () => prevPage());
  $("next").addEventListener("click", () => nextPage());
  $("goto").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const id = $("goto-id").value.trim();
    if (id !== "") openById(Number(id));
  });
  $("select-page").addEventListener("change", (ev) => {
    for (const r of state.rows) { if (ev.target.checked) state.selected.add(r.id); else state.selected.delete(r.id); }
    renderRows();
  });
  $("bulk-relabel").addEventListener("click", bulkRelabel);
  $("bulk-delete").addEventListener("click", bulkDelete);
  document.addEventListener("keydown", onKey);
}

function onKey(ev) {
  const typing = ev.target instanceof HTMLInputElement || ev.target instanceof HTMLSelectElement ||
    ev.target instanceof HTMLTextAreaElement;
  if (ev.key === "Escape") { if (typing) ev.target.blur(); return; }
  if (typing || ev.ctrlKey || ev.metaKey || ev.altKey || $("app").hidden) return;
  const actions = {
    j: () => move(1), ArrowDown: () => move(1), k: () => move(-1), ArrowUp: () => move(-1),
    n: () => nextPage(), p: () => prevPage(),
    x: () => { if (state.entry) toggleSelect(state.entry.id, !state.selected.has(state.entry.id)); renderRows(); },
    r: () => { const q = $("relabel-q"); if (q && !q.disabled) { q.focus(); q.select(); } },
    "/": () => $("filters").elements.source.focus(),
  };
  const action = actions[ev.key];
  if (action) { ev.preventDefault(); action(); }
}

document.addEventListener("DOMContentLoaded", () => { start(); });
