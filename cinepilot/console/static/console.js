// cinepilot console: draws what the server computes (/ws) and edits a [shots] table.
// No build step: plain browser JavaScript. The server validates every table with the
// same code as `cinepilot check` (POST /api/validate) and sends it (POST /api/shot).
"use strict";

const $ = (id) => document.getElementById(id);
const SEQ = "shots.sequences[0]";
let CONFIG = null;
let VIEW = null;
let activePoint = null; // {target, row}: the composition point the frame drag moves
let dragging = false;
let validateTimer = null;

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "text") e.textContent = v;
    else if (k === "dataset") Object.assign(e.dataset, v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

function field(label, path, attrs = {}, value = undefined) {
  const input = el("input", { type: "number", step: "any", ...attrs, dataset: { path } });
  if (value !== undefined && value !== null) input.value = String(value);
  input.addEventListener("input", scheduleValidate);
  const wrap = el("span", {}, el("label", {}, label + " ", input), el("div", { class: "msg", dataset: { for: path } }));
  return { wrap, input };
}

function num(input) {
  const v = input.valueAsNumber;
  return Number.isFinite(v) ? v : undefined;
}

// ------------------------------------------------------------------------- editor

function buildEditor() {
  const modes = $("focus-mode");
  for (const m of CONFIG.focus_modes) modes.append(el("option", { value: m, text: m }));
  const seq0 = (CONFIG.shots.sequences || [])[0] || {};
  const focus = seq0.focus || null;
  if (focus) modes.value = focus.mode;
  modes.addEventListener("change", () => { buildFocusFields(null); scheduleValidate(); });
  buildFocusFields(focus);
  const presetList = el("datalist", { id: "preset-names" });
  for (const p of CONFIG.presets) presetList.append(el("option", { value: p.name, text: p.description }));
  document.body.append(presetList);
  const box = $("targets");
  for (const t of CONFIG.targets) box.append(targetFieldset(t, (seq0.targets || {})[t.id]));
  for (const id of ["seq-name", "seq-duration", "raw-mode", "shots-json"]) {
    $(id).addEventListener("input", scheduleValidate);
  }
  $("validate").addEventListener("click", validateNow);
  $("send").addEventListener("click", send);
  const frame = $("frame");
  frame.addEventListener("pointerdown", (e) => { if (activePoint) { dragging = true; dragTo(e); } });
  frame.addEventListener("pointermove", (e) => { if (dragging) dragTo(e); });
  window.addEventListener("pointerup", () => { if (dragging) { dragging = false; scheduleValidate(); } });
  validateNow();
}

function targetSelect(id, value, path) {
  const s = el("select", { id, dataset: { path } });
  for (const t of CONFIG.targets) s.append(el("option", { value: t.id, text: t.id }));
  if (value) s.value = value;
  s.addEventListener("change", scheduleValidate);
  return el("span", {}, el("label", {}, id.replace("focus-", "") + " ", s),
            el("div", { class: "msg", dataset: { for: path } }));
}

const FOCUS_FIELDS = {
  relative: [["near_offset_m", -2.5], ["far_offset_m", 1.0]],
  isolate: [["near_offset_m", -0.5], ["far_offset_m", 0.5]],
  deep: [["near_margin_m", 1.0]],
  rack: [["start_after_s", 0.0], ["rack_duration_s", 2.0], ["near_offset_m", -0.5], ["far_offset_m", 0.5]],
  explicit: [["near_m", 3.0], ["far_m", 10.0]],
};

function buildFocusFields(initial) {
  const box = $("focus-fields");
  box.replaceChildren();
  const mode = $("focus-mode").value;
  if (!mode) return;
  const p = SEQ + ".focus";
  const init = initial && initial.mode === mode ? initial : {};
  if (mode === "relative" || mode === "isolate") box.append(targetSelect("focus-target", init.target, p + ".target"));
  if (mode === "rack") {
    box.append(targetSelect("focus-from_target", init.from_target, p + ".from_target"));
    box.append(targetSelect("focus-to_target", init.to_target || (CONFIG.targets[1] || {}).id, p + ".to_target"));
  }
  if (mode === "deep") {
    const chosen = new Set(init.targets || CONFIG.targets.map((t) => t.id));
    for (const t of CONFIG.targets) {
      const c = el("input", { type: "checkbox", class: "deep-target", value: t.id });
      c.checked = chosen.has(t.id);
      c.addEventListener("change", scheduleValidate);
      box.append(el("label", {}, c, " " + t.id));
    }
  }
  for (const [name, def] of FOCUS_FIELDS[mode]) {
    const f = field(name, p + "." + name, { id: "focus-" + name }, init[name] ?? def);
    box.append(f.wrap);
  }
  for (const w of ["near_weight", "far_weight"]) box.append(field(w, p + "." + w, { id: "focus-" + w }, init[w]).wrap);
}

function targetFieldset(t, init) {
  const p = `${SEQ}.targets.${t.id}`;
  const fs = el("fieldset", { class: "target", dataset: { target: t.id, path: p } });
  const include = el("input", { type: "checkbox", class: "include" });
  include.checked = !!init;
  include.addEventListener("change", scheduleValidate);
  fs.append(el("legend", {}, include, " " + t.id));
  const presets = el("input", { class: "presets", list: "preset-names", placeholder: "presets, e.g. cowboy, high_angle",
                                dataset: { path: p + ".presets" }, size: 34 });
  presets.value = ((init || {}).presets || []).join(", ");
  presets.addEventListener("input", scheduleValidate);
  fs.append(el("label", { class: "block" }, "presets ", presets), el("div", { class: "msg", dataset: { for: p + ".presets" } }));
  const rows = el("div", { class: "points", dataset: { path: p + ".composition" } });
  fs.append(el("div", { class: "block", text: "composition (pick a point, then drag on the frame):" }), rows,
            el("div", { class: "msg", dataset: { for: p + ".composition" } }));
  for (const [name, xy] of Object.entries((init || {}).composition || {})) rows.append(pointRow(t, name, xy));
  const add = el("button", { type: "button", text: "add point" });
  add.addEventListener("click", () => { const r = pointRow(t, t.points[0], [0.5, 0.5]); rows.append(r); pick(t.id, r); scheduleValidate(); });
  fs.append(add);
  for (const name of ["distance_m", "relative_yaw_rad", "relative_pitch_rad", "image_weight", "rotation_weight", "distance_weight"]) {
    const f = field(name, p + "." + name, { class: "tf-" + name }, (init || {})[name]);
    fs.append(f.wrap);
  }
  return fs;
}

function pointRow(t, name, xy) {
  const row = el("div", { class: "point-row" });
  const s = el("select", { class: "point-name" });
  for (const n of t.points) s.append(el("option", { value: n, text: n }));
  s.value = name;
  const x = el("input", { type: "number", step: "0.01", class: "px", value: String(xy[0]) });
  const y = el("input", { type: "number", step: "0.01", class: "py", value: String(xy[1]) });
  const pickB = el("button", { type: "button", text: "pick" });
  const del = el("button", { type: "button", text: "×" });
  pickB.addEventListener("click", () => pick(t.id, row));
  del.addEventListener("click", () => { if (activePoint && activePoint.row === row) activePoint = null; row.remove(); scheduleValidate(); });
  for (const i of [s, x, y]) i.addEventListener("input", scheduleValidate);
  row.append(s, " x ", x, " y ", y, " ", pickB, del);
  return row;
}

function pick(target, row) {
  for (const r of document.querySelectorAll(".point-row")) r.classList.remove("active");
  row.classList.add("active");
  activePoint = { target, row };
}

function dragTo(e) {
  const c = $("frame");
  const r = c.getBoundingClientRect();
  const x = Math.min(Math.max((e.clientX - r.left) / r.width, 0), 1);
  const y = Math.min(Math.max((e.clientY - r.top) / r.height, 0), 1);
  activePoint.row.querySelector(".px").value = x.toFixed(3);
  activePoint.row.querySelector(".py").value = y.toFixed(3);
  if (VIEW) drawFrame(VIEW.frame);
}

function buildTable() {
  if ($("raw-mode").checked) return JSON.parse($("shots-json").value);
  const name = $("seq-name").value;
  const seq = { name, targets: {} };
  const dur = num($("seq-duration"));
  if (dur !== undefined) seq.duration_s = dur;
  const mode = $("focus-mode").value;
  if (mode) {
    const f = { mode };
    for (const k of ["target", "from_target", "to_target"]) { const s = $("focus-" + k); if (s) f[k] = s.value; }
    if (mode === "deep") f.targets = [...document.querySelectorAll(".deep-target")].filter((c) => c.checked).map((c) => c.value);
    for (const [k] of FOCUS_FIELDS[mode].concat([["near_weight"], ["far_weight"]])) {
      const v = num($("focus-" + k)); if (v !== undefined) f[k] = v;
    }
    seq.focus = f;
  }
  for (const fs of document.querySelectorAll("fieldset.target")) {
    if (!fs.querySelector(".include").checked) continue;
    const shot = {};
    const presets = fs.querySelector(".presets").value.split(",").map((s) => s.trim()).filter(Boolean);
    if (presets.length) shot.presets = presets;
    const comp = {};
    for (const row of fs.querySelectorAll(".point-row")) {
      comp[row.querySelector(".point-name").value] = [num(row.querySelector(".px")) ?? 0.5, num(row.querySelector(".py")) ?? 0.5];
    }
    if (Object.keys(comp).length) shot.composition = comp;
    for (const input of fs.querySelectorAll("input[type=number][data-path]")) {
      const v = num(input); if (v !== undefined) shot[input.dataset.path.split(".").pop()] = v;
    }
    seq.targets[fs.dataset.target] = shot;
  }
  const table = { name: "console: " + name, sequences: [seq] };
  if (CONFIG.shots.default_weights) table.default_weights = CONFIG.shots.default_weights;
  if (CONFIG.shots.blend_s !== undefined) table.blend_s = CONFIG.shots.blend_s;
  return table;
}

function scheduleValidate() {
  clearTimeout(validateTimer);
  validateTimer = setTimeout(validateNow, 250);
}

async function post(url, table) {
  const r = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(table) });
  return r.json();
}

function tableOrIssue() {
  try {
    const table = buildTable();
    if (!$("raw-mode").checked) $("shots-json").value = JSON.stringify(table, null, 1);
    return { table };
  } catch (err) {
    return { issues: [{ path: "(json)", text: "the JSON below is not valid: " + err.message, message: String(err) }] };
  }
}

async function validateNow() {
  const { table, issues } = tableOrIssue();
  if (issues) return showIssues(issues, false);
  const res = await post("/api/validate", table);
  showIssues(res.issues, res.valid);
}

async function send() {
  const { table, issues } = tableOrIssue();
  const v = $("verdict");
  if (issues) { showIssues(issues, false); return; }
  v.dataset.accepted = "";
  v.textContent = "sending…";
  const res = await post("/api/shot", table);
  showIssues(res.issues, res.accepted);
  v.dataset.accepted = String(!!res.accepted);
  v.dataset.source = res.source || "";
  if (res.accepted) v.textContent = `accepted by the daemon: "${res.shot}"`;
  else if (res.source === "validator") v.textContent = "refused by the validator (not sent): " + res.issues.map((i) => i.text).join("; ");
  else if (res.source === "daemon") v.textContent = "refused by the daemon: " + res.issues.map((i) => i.text).join("; ");
  else v.textContent = "no verdict: " + res.issues.map((i) => i.text).join("; ");
}

function showIssues(issues, valid) {
  for (const e of document.querySelectorAll(".invalid")) e.classList.remove("invalid");
  for (const m of document.querySelectorAll(".msg")) m.textContent = "";
  const list = $("issues");
  list.replaceChildren();
  $("validation").textContent = valid ? "valid shot script" : `${issues.length} issue(s)`;
  $("validation").dataset.valid = String(!!valid);
  const paths = [...document.querySelectorAll("[data-path]")].map((e) => e.dataset.path);
  for (const issue of issues) {
    list.append(el("li", { text: issue.text }));
    // The deepest field whose path the issue's path starts with shows it inline.
    const best = paths.filter((p) => issue.path === p || issue.path.startsWith(p + ".") || issue.path.startsWith(p + "["))
      .sort((a, b) => b.length - a.length)[0];
    if (!best) continue;
    for (const e of document.querySelectorAll(`[data-path="${CSS.escape(best)}"]`)) e.classList.add("invalid");
    const msg = document.querySelector(`.msg[data-for="${CSS.escape(best)}"]`);
    if (msg) msg.textContent = (msg.textContent ? msg.textContent + "; " : "") + issue.message;
  }
}

// ------------------------------------------------------------------------- live view

function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  ws.onmessage = (e) => render(JSON.parse(e.data));
  ws.onopen = () => setConn("live", "ok");
  ws.onclose = () => { setConn("disconnected from the console", "bad"); setTimeout(connect, 1000); };
}

function setConn(text, cls) {
  const c = $("connection");
  c.textContent = text;
  c.className = "conn " + cls;
}

function fmt(v, digits = 1, unit = "") {
  return v === null || v === undefined ? "–" : Number(v).toFixed(digits) + unit;
}

function render(view) {
  VIEW = view;
  const st = view.status;
  const badge = $("state");
  badge.dataset.state = st ? st.state : "unknown";
  badge.textContent = st ? st.state : "no status";
  $("reason").textContent = st ? st.reason : "waiting for the daemon's status";
  setConn(view.connected ? `live · status ${fmt(view.status_age_s, 1, " s")} old` : "no status from the daemon", view.connected ? "ok" : "bad");
  renderHealth(st);
  renderTimeline(view.timeline);
  drawFrame(view.frame);
  drawMap(view.map);
  if (view.verdict && !$("verdict").textContent) {
    const v = view.verdict;
    $("verdict").dataset.accepted = String(!!v.accepted);
    $("verdict").textContent = `last verdict: ${v.accepted ? "accepted" : "refused"}` + (v.shot ? ` "${v.shot}"` : "");
  }
}

function row(table, name, value, cls = "") {
  table.append(el("tr", {}, el("td", { text: name }), el("td", { text: value, class: cls })));
}

function renderHealth(st) {
  const h = $("health");
  const s = $("solve");
  h.replaceChildren();
  s.replaceChildren();
  if (!st) return;
  const l = st.link || {};
  row(h, "link", l.alive ? `alive · ${l.mode} · ${l.armed ? "armed" : "disarmed"} · ${l.airborne ? "airborne" : "on ground"}` : "lost", l.alive ? "ok" : "bad");
  row(h, "heartbeat age", fmt(l.heartbeat_age_s, 2, " s"));
  const targets = (st.inputs || {}).targets || {};
  for (const [id, t] of Object.entries(targets)) row(h, "target " + id, `${t.stale ? "stale" : "fresh"} · ${fmt(t.age_s, 2, " s")}`, t.stale ? "bad" : "ok");
  if (!Object.keys(targets).length) row(h, "targets", "none tracked", "bad");
  const lensLost = (st.inputs || {}).lens_lost;
  row(h, "lens", lensLost ? "telemetry lost" : "ok", lensLost ? "bad" : "ok");
  row(h, "bus dropped", String((st.inputs || {}).bus_dropped ?? 0));
  const rejects = Object.entries(st.rejects || {}).map(([k, v]) => `${k} ${v}`).join(", ");
  row(h, "rejected", rejects || "none");
  const sv = st.solve || {};
  row(s, "last solve", fmt(sv.last_ms, 1, " ms"));
  row(s, "p99", fmt(sv.p99_ms, 1, " ms"));
  row(s, "failures", String(sv.failures ?? 0), sv.failures ? "bad" : "");
  if (st.costs) row(s, "cost", `total ${fmt(st.costs.total, 1)} · image ${fmt(st.costs.image, 1)} · dof ${fmt(st.costs.dof, 1)}`);
}

function renderTimeline(tl) {
  const box = $("timeline");
  box.replaceChildren();
  const end = tl.end_s ?? Math.max(...tl.sequences.map((s) => s.start_s)) + 15;
  tl.sequences.forEach((s, i) => {
    const stop = s.end_s ?? end;
    const d = el("div", { text: s.name, title: `${s.start_s} s → ${s.end_s ?? "∞"} s` });
    d.style.flex = String(Math.max(stop - s.start_s, 0.5));
    if (i === tl.current) d.classList.add("current");
    box.append(d);
  });
  const cur = tl.current === null ? null : tl.sequences[tl.current];
  if (!tl.known) {
    $("timeline-text").textContent = `flying "${tl.daemon_shot}" (sent before this console started: its timeline is not known here)`;
    return;
  }
  $("timeline-text").textContent = cur
    ? `${tl.name || "script"}: ${cur.name} · t = ${fmt(tl.script_time_s, 1, " s")} · ` +
      (tl.finished ? "script finished (holding)" : tl.time_left_s === null ? "until replaced" : `${fmt(tl.time_left_s, 1, " s")} left`)
    : `${tl.name || "script"}: not started`;
}

function drawFrame(f) {
  const c = $("frame");
  const g = c.getContext("2d");
  const W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  g.strokeStyle = "#56606b";
  g.setLineDash([6, 6]);
  for (const t of f.thirds) {
    g.beginPath(); g.moveTo(t * W, 0); g.lineTo(t * W, H); g.stroke();
    g.beginPath(); g.moveTo(0, t * H); g.lineTo(W, t * H); g.stroke();
  }
  g.setLineDash([]);
  g.font = "14px sans-serif";
  // Composition targets of the active sequence (what the MPC aims for).
  for (const p of f.composition) {
    g.strokeStyle = "#ffd54f";
    g.beginPath(); g.arc(p.x * W, p.y * H, 10, 0, 2 * Math.PI); g.stroke();
    g.beginPath(); g.moveTo(p.x * W - 14, p.y * H); g.lineTo(p.x * W + 14, p.y * H);
    g.moveTo(p.x * W, p.y * H - 14); g.lineTo(p.x * W, p.y * H + 14); g.stroke();
    g.fillStyle = "#ffd54f"; g.fillText(`${p.target}.${p.point}`, p.x * W + 12, p.y * H - 12);
  }
  // The shot being edited, in another colour.
  for (const r of document.querySelectorAll("fieldset.target")) {
    if (!r.querySelector(".include").checked) continue;
    for (const row of r.querySelectorAll(".point-row")) {
      const x = num(row.querySelector(".px")), y = num(row.querySelector(".py"));
      if (x === undefined || y === undefined) continue;
      g.strokeStyle = row.classList.contains("active") ? "#ff80ab" : "#ce93d8";
      g.strokeRect(x * W - 8, y * H - 8, 16, 16);
    }
  }
  // Each target's body points as the planned camera will see them.
  for (const t of f.targets) {
    const pts = t.points.filter((p) => p.x !== null && p.y !== null).sort((a, b) => a.y - b.y);
    g.strokeStyle = "#90caf9";
    g.lineWidth = 2;
    g.beginPath();
    pts.forEach((p, i) => (i ? g.lineTo(p.x * W, p.y * H) : g.moveTo(p.x * W, p.y * H)));
    g.stroke();
    g.lineWidth = 1;
    for (const p of pts) {
      g.fillStyle = p.sharp === false ? "#78909c" : "#66bb6a";
      g.beginPath(); g.arc(p.x * W, p.y * H, 4, 0, 2 * Math.PI); g.fill();
    }
    if (pts.length) { g.fillStyle = "#e3f2fd"; g.fillText(`${t.id} ${fmt(t.distance_m, 1, " m")}`, pts[0].x * W + 8, pts[0].y * H); }
  }
  if (!f.camera) { g.fillStyle = "#bbb"; g.fillText("no plan yet: the frame appears once the daemon plans", 20, 30); }
  c.dataset.seq = String(f.seq);
  c.dataset.targets = String(f.targets.filter((t) => t.points.length).length);
  const cam = f.camera;
  $("frame-info").textContent = cam ? `f ${fmt(cam.focal_length_mm, 0, " mm")} · f/${fmt(cam.f_number, 1)} · focus ${fmt(cam.focus_distance_m, 1, " m")} · #${f.seq}` : `#${f.seq}`;
  const d = f.dof;
  $("dof").textContent = d
    ? `sharp ${fmt(d.near_m, 1)} – ${d.far_m === null ? "∞" : fmt(d.far_m, 1)} m: ` +
      f.targets.map((t) => `${t.id} ${fmt(t.depth_m, 1, " m")} ${t.depth_m !== null && t.depth_m >= d.near_m && (d.far_m === null || t.depth_m <= d.far_m) ? "sharp" : "soft"}`).join(" · ")
    : "depth of field: –";
  drawDofBand(g, W, H, f);
}

function drawDofBand(g, W, H, f) {
  // A depth scale along the bottom: the sharp band and where each target is.
  const maxD = 30, y = H - 18, x0 = 20, x1 = W - 20;
  const X = (d) => x0 + (x1 - x0) * Math.min(d, maxD) / maxD;
  g.fillStyle = "rgba(0,0,0,0.45)"; g.fillRect(x0 - 10, y - 14, x1 - x0 + 20, 28);
  if (f.dof) {
    g.fillStyle = "rgba(102,187,106,0.6)";
    g.fillRect(X(f.dof.near_m), y - 6, X(f.dof.far_m === null ? maxD : f.dof.far_m) - X(f.dof.near_m), 12);
  }
  g.fillStyle = "#e3f2fd";
  for (const t of f.targets) if (t.depth_m !== null) { g.fillRect(X(t.depth_m) - 1, y - 10, 3, 20); g.fillText(t.id, X(t.depth_m) + 4, y - 2); }
  g.fillStyle = "#aaa"; g.fillText(`0 – ${maxD} m`, x1 - 60, y + 10);
}

function drawMap(m) {
  const c = $("map");
  const g = c.getContext("2d");
  const W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  // Zoomed to what is there (at least 20 m across), never wider than the geofence.
  const pts = [[0, 0], ...m.path, ...m.targets.map((t) => [t.north_m, t.east_m])];
  if (m.vehicle) pts.push(m.vehicle);
  const far = Math.max(...pts.map((p) => Math.hypot(p[0] || 0, p[1] || 0)));
  const R = Math.min(m.geofence_radius_m * 1.1, Math.max(20, far * 1.4));
  const s = Math.min(W, H) / (2 * R);
  // north up, east right
  const P = (n, e) => [W / 2 + e * s, H / 2 - n * s];
  g.strokeStyle = "#ef5350"; g.setLineDash([4, 4]);
  g.beginPath(); g.arc(W / 2, H / 2, m.geofence_radius_m * s, 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
  g.fillStyle = "#fff"; g.font = "12px sans-serif";
  g.fillText(`${Math.round(R)} m centre to edge · geofence ${m.geofence_radius_m} m`, 8, H - 8);
  const [hx, hy] = P(0, 0); g.fillRect(hx - 3, hy - 3, 6, 6); g.fillText("home", hx + 5, hy + 12);
  if (m.fov) {
    const [ox, oy] = P(m.fov.origin[0], m.fov.origin[1]);
    const a = m.fov.yaw_rad, h = m.fov.half_angle_rad, r = m.fov.range_m;
    const [lx, ly] = P(m.fov.origin[0] + r * Math.cos(a - h), m.fov.origin[1] + r * Math.sin(a - h));
    const [rx, ry] = P(m.fov.origin[0] + r * Math.cos(a + h), m.fov.origin[1] + r * Math.sin(a + h));
    g.fillStyle = "rgba(255,213,79,0.18)"; g.beginPath(); g.moveTo(ox, oy); g.lineTo(lx, ly); g.lineTo(rx, ry); g.closePath(); g.fill();
  }
  if (m.path.length) {
    g.strokeStyle = "#4fc3f7"; g.lineWidth = 2; g.beginPath();
    m.path.forEach((p, i) => { const [x, y] = P(p[0], p[1]); i ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke(); g.lineWidth = 1;
  }
  for (const t of m.targets) {
    const [x, y] = P(t.north_m, t.east_m);
    g.strokeStyle = "#ffb74d"; g.beginPath(); g.arc(x, y, m.min_target_distance_m * s, 0, 2 * Math.PI); g.stroke();
    g.fillStyle = "#ffb74d"; g.beginPath(); g.arc(x, y, 4, 0, 2 * Math.PI); g.fill();
    if (t.heading_rad !== null) { g.beginPath(); g.moveTo(x, y); g.lineTo(x + 12 * Math.sin(t.heading_rad), y - 12 * Math.cos(t.heading_rad)); g.stroke(); }
    g.fillText(t.id, x + 6, y - 6);
  }
  if (m.vehicle) {
    const [x, y] = P(m.vehicle[0], m.vehicle[1]);
    g.fillStyle = "#4fc3f7"; g.beginPath(); g.arc(x, y, 6, 0, 2 * Math.PI); g.fill();
    g.fillText(`drone ${fmt(-m.vehicle[2], 1, " m")} up`, x + 8, y + 14);
  }
}

async function boot() {
  CONFIG = await (await fetch("/api/config")).json();
  $("vehicle").textContent = CONFIG.vehicle;
  buildEditor();
  connect();
}

boot();
