// AR.Drone operator console: renders the 25 Hz state stream and sends operator requests.
// Map coordinates: SVG x = world x, SVG y = -world y (world y is to the left, z up).
"use strict";

const params = new URLSearchParams(window.location.search);
const token = params.get("token");
const clientId = sessionStorage.getItem("console-client") ||
  ("browser-" + Math.random().toString(36).slice(2, 8));
sessionStorage.setItem("console-client", clientId);

const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2, unit = "") => (v === null || v === undefined || Number.isNaN(v)) ? "–" : Number(v).toFixed(d) + unit;

let ws = null;
let state = null;
let ended = false;
let mission = null;
const trail = [];
const held = new Set();
const TELEOP_PERIOD_MS = 50;  // 20 Hz stick refresh while a key is held (the dead-man is 250 ms)

// key -> [axis, sign] in AT*PCMD senses: pitch < 0 forward, roll > 0 right, gaz > 0 up, yaw > 0 clockwise
const KEYMAP = {
  w: ["pitch", -1], arrowup: ["pitch", -1], s: ["pitch", 1], arrowdown: ["pitch", 1],
  a: ["roll", -1], arrowleft: ["roll", -1], d: ["roll", 1], arrowright: ["roll", 1],
  r: ["gaz", 1], f: ["gaz", -1], q: ["yaw", -1], e: ["yaw", 1],
};

function gain() { return Number($("gain").value); }

function sticks() {
  const s = { pitch: 0, roll: 0, gaz: 0, yaw: 0 };
  for (const key of held) {
    const m = KEYMAP[key];
    if (m) { s[m[0]] += m[1] * gain(); }
  }
  for (const k of Object.keys(s)) { s[k] = Math.max(-1, Math.min(1, s[k])); }
  return s;
}

function send(body) {
  if (token) { body.token = token; }
  if (ws && ws.readyState === WebSocket.OPEN) {
    ws.send(JSON.stringify(Object.assign({ type: "command" }, body)));
    return;
  }
  body.client = clientId;
  fetch("/api/command", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })
    .then((r) => r.json().then((j) => showReply(Object.assign({ status: r.status }, j))));
}

function control(op) {
  const body = { type: "control", op: op };
  if (token) { body.token = token; }
  if (ws && ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(body)); }
}

function showReply(reply) {
  const el = $("reply");
  if (reply.error) { el.textContent = (reply.action ? reply.action + ": " : "") + reply.error; }
  else if (reply.action) { el.textContent = reply.action + ": sent"; }
  else if ("control_holder" in reply) { el.textContent = "control: " + (reply.control_holder || "nobody"); }
}

function connect() {
  const proto = window.location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${window.location.host}/ws?client=${encodeURIComponent(clientId)}`);
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "pill ok"; };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "state") { render(msg); } else if (msg.type === "reply") { showReply(msg); }
  };
  ws.onclose = () => {
    $("conn").textContent = ended ? "flight ended" : "disconnected";
    $("conn").className = "pill bad";
    if (!ended) { setTimeout(connect, 1000); }
  };
}

function setupMap(m) {
  mission = m;
  $("mission-name").textContent = "· " + m.name + (m.manual_flight ? " (manual flight)" : "");
  const f = m.geofence;
  const pad = 0.5;
  $("map").setAttribute("viewBox", `${f.x_min_m - pad} ${-f.y_max_m - pad} ${f.x_max_m - f.x_min_m + 2 * pad} ${f.y_max_m - f.y_min_m + 2 * pad}`);
  const fence = $("fence");
  fence.setAttribute("x", f.x_min_m); fence.setAttribute("y", -f.y_max_m);
  fence.setAttribute("width", f.x_max_m - f.x_min_m); fence.setAttribute("height", f.y_max_m - f.y_min_m);
  if (!m.manual_flight) {
    $("route").setAttribute("points", m.checkpoints.map((p) => `${p[0]},${-p[1]}`).join(" "));
    const g = $("checkpoints");
    m.checkpoints.forEach((p, i) => {
      const c = document.createElementNS("http://www.w3.org/2000/svg", "circle");
      c.setAttribute("cx", p[0]); c.setAttribute("cy", -p[1]);
      c.setAttribute("r", Math.max(m.checkpoint_radius_m, 0.1));
      c.setAttribute("class", "checkpoint"); c.setAttribute("id", "cp-" + i);
      g.appendChild(c);
    });
  }
  if (!m.manual_flight) { $("btn-takeoff").disabled = true; }
}

function place(el, xy) {
  if (!xy || xy[0] === null || xy[0] === undefined) { el.classList.add("hidden"); return; }
  el.classList.remove("hidden");
  el.setAttribute("cx", xy[0]); el.setAttribute("cy", -xy[1]);
}

function render(s) {
  state = s;
  ended = s.ended;
  if (s.position_m) {
    const last = trail[trail.length - 1];
    if (!last || Math.hypot(last[0] - s.position_m[0], last[1] - s.position_m[1]) > 0.02) {
      trail.push([s.position_m[0], s.position_m[1]]);
      if (trail.length > 3000) { trail.shift(); }
      $("trail").setAttribute("points", trail.map((p) => `${p[0].toFixed(3)},${(-p[1]).toFixed(3)}`).join(" "));
    }
  }
  place($("drone"), s.position_m);
  place($("estimate"), s.estimate ? [s.estimate.x_m, s.estimate.y_m] : null);
  place($("truth"), s.truth_m);
  place($("reference"), s.reference_m);
  const plan = $("plan");
  if (s.estimate && s.plan_velocity_mps) {
    plan.classList.remove("hidden");
    plan.setAttribute("x1", s.estimate.x_m); plan.setAttribute("y1", -s.estimate.y_m);
    plan.setAttribute("x2", s.estimate.x_m + s.plan_velocity_mps[0]); plan.setAttribute("y2", -(s.estimate.y_m + s.plan_velocity_mps[1]));
  } else { plan.classList.add("hidden"); }
  if (mission && !mission.manual_flight) {
    for (let i = 1; i < mission.checkpoints.length; i++) {
      const c = $("cp-" + i);
      if (c) { c.classList.toggle("reached", i - 1 < s.target_index); }
    }
  }
  const op = s.operator || {};
  $("phase").textContent = s.phase;
  $("fsm").textContent = s.fsm_state || "–";
  $("mode").textContent = (op.mode || "–") + (op.deadman ? " (dead-man: hover)" : "") + (op.waiting_for_takeoff ? " (waiting for take-off)" : "");
  $("segment").textContent = `${s.target_index} / ${s.segment_index === null ? "–" : s.segment_index}`;
  $("planned").textContent = fmt(s.planned_speed_mps, 2, " m/s");
  $("altitude").textContent = fmt(s.altitude_m, 2, " m");
  const a = s.attitude_deg || {};
  $("attitude").textContent = `${fmt(a.pitch, 1)}° / ${fmt(a.roll, 1)}° / ${fmt(a.yaw, 1)}°`;
  $("speed").textContent = fmt(s.speed_mps, 2, " m/s");
  $("battery").textContent = s.battery_percent === null || s.battery_percent === undefined ? "–" : s.battery_percent + " %";
  $("flight-state").textContent = s.flight_state || "–";
  $("state-bits").textContent = (s.state_bits || []).join(" ") || "–";
  $("position").textContent = s.position_m ? s.position_m.map((v) => fmt(v, 2)).join(", ") + (s.mocap_valid ? "" : " (invalid)") : "–";
  if (a.pitch !== null && a.pitch !== undefined) {
    $("horizon-g").setAttribute("transform", `rotate(${-a.roll}) translate(0 ${a.pitch * 2})`);
  }
  $("navdata-hz").textContent = fmt(s.navdata_hz, 0, " Hz");
  $("mocap-hz").textContent = fmt(s.mocap_hz, 0, " Hz") + ", age " + fmt(s.mocap_age_s === null ? null : s.mocap_age_s * 1000, 0, " ms");
  $("at-hz").textContent = fmt(s.at_hz, 0, " Hz");
  $("dropped").textContent = `${s.navdata_dropped} / ${s.navdata_bad}`;
  $("failsafe").textContent = s.failsafe ? `${s.failsafe.action}: ${(s.failsafe.reasons || []).join("; ")}` : "none";
  const banner = $("banner");
  if (s.banner) { banner.textContent = s.banner + " active"; banner.className = "banner " + s.banner; }
  else { banner.className = "banner hidden"; }
  const ol = $("events");
  for (const e of s.events || []) {
    const li = document.createElement("li");
    li.textContent = `[${Number(e.time_s).toFixed(2)} s] ${e.source}: ${e.kind} – ${e.detail}`;
    li.className = "ev-" + e.source;
    ol.insertBefore(li, ol.firstChild);
  }
  while (ol.childElementCount > 500) { ol.removeChild(ol.lastChild); }
  const holder = s.control_holder;
  const mine = holder === clientId;
  const cs = $("control-status");
  cs.textContent = holder ? (mine ? "you have control" : `control: ${holder} (read-only)`) : "control: nobody";
  cs.className = "pill" + (mine ? " ok" : (holder ? " bad" : ""));
  for (const id of ["btn-land", "btn-hover", "btn-pause", "btn-resume", "btn-release"]) {
    $(id).disabled = ended || (holder !== null && !mine);
  }
  $("btn-takeoff").disabled = ended || !op.waiting_for_takeoff || (holder !== null && !mine);
  $("btn-emergency").disabled = ended;
  if (s.video_frames > 0 && $("video").classList.contains("hidden")) {
    $("video").src = "/api/video.mjpeg";
    $("video").classList.remove("hidden");
    $("no-video").classList.add("hidden");
  }
}

document.addEventListener("keydown", (ev) => {
  const key = ev.key.toLowerCase();
  if (key === " " || key === "spacebar") {
    ev.preventDefault();
    held.clear();
    send({ action: "hover" });
    return;
  }
  if (!(key in KEYMAP)) { return; }
  ev.preventDefault();
  if (!held.has(key)) { held.add(key); send(Object.assign({ action: "manual" }, sticks())); }
});
document.addEventListener("keyup", (ev) => { held.delete(ev.key.toLowerCase()); });
window.addEventListener("blur", () => held.clear());  // keys let go while away: the dead-man hovers
setInterval(() => { if (held.size) { send(Object.assign({ action: "manual" }, sticks())); } }, TELEOP_PERIOD_MS);

$("btn-takeoff").onclick = () => send({ action: "takeoff" });
$("btn-land").onclick = () => send({ action: "land" });
$("btn-hover").onclick = () => send({ action: "hover" });
$("btn-pause").onclick = () => send({ action: "pause" });
$("btn-resume").onclick = () => send({ action: "resume" });
$("btn-release").onclick = () => control("release");
$("btn-emergency").onclick = () => $("confirm").classList.remove("hidden");
$("confirm-yes").onclick = () => { $("confirm").classList.add("hidden"); send({ action: "emergency" }); };
$("confirm-no").onclick = () => $("confirm").classList.add("hidden");
// A clicked button keeps no focus, so Space stays "hover" and never re-clicks it.
for (const b of document.querySelectorAll("button")) { b.addEventListener("click", () => b.blur()); }
$("gain").oninput = () => { $("gain-v").textContent = $("gain").value; };
$("gain").onkeydown = (ev) => ev.preventDefault();  // arrows fly the drone, not the slider

fetch("/api/mission").then((r) => r.json()).then((m) => { setupMap(m); connect(); });
