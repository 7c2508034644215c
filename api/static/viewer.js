// delaygcs live viewer: reads /missions/{id}/events (SSE) and /vehicles, draws a north-up map.
"use strict";
const $ = (id) => document.getElementById(id);
const canvas = $("map");
const ctx = canvas.getContext("2d");
const state = { missionId: null, snap: null, mission: null, vehicles: [], link: null,
                trails: {}, source: null };

function headers(json) {
  const h = json ? { "Content-Type": "application/json" } : {};
  const tok = $("token").value.trim();
  if (tok) h["Authorization"] = "Bearer " + tok;
  return h;
}
async function api(method, path, body) {
  const r = await fetch(path, { method, headers: headers(method !== "GET"),
                                body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (!r.ok) {
    const d = data && data.detail;
    const msg = Array.isArray(d) ? d.map((x) => x.msg).join("; ") : (d || r.statusText);
    throw new Error(r.status + ": " + msg);
  }
  return data;
}
function say(text) { $("message").textContent = text; }
const fmt = (v, d = 2) => (v === null || v === undefined ? "-" : Number(v).toFixed(d));

// ---------------------------------------------------------------- map geometry (north up)
function view() {
  const pts = [];
  const s = state.snap;
  if (s) {
    pts.push(s.own.pos_ned_m, s.goal_ned_m);
    s.intruders.forEach((m) => pts.push(m.pos_ned_m));
    s.horizon.forEach((h) => pts.push(h.center_ned_m));
  }
  Object.values(state.trails).forEach((t) => t.forEach((p) => pts.push(p)));
  state.vehicles.forEach((v) => v.pos_ned_m && pts.push(v.pos_ned_m));
  if (!pts.length) pts.push([0, 0, 0]);
  let nMin = Infinity, nMax = -Infinity, eMin = Infinity, eMax = -Infinity;
  pts.forEach((p) => { nMin = Math.min(nMin, p[0]); nMax = Math.max(nMax, p[0]);
                       eMin = Math.min(eMin, p[1]); eMax = Math.max(eMax, p[1]); });
  const span = Math.max(nMax - nMin, eMax - eMin, 20) * 1.15;
  const scale = Math.min(canvas.width, canvas.height) / span;
  return { nC: (nMin + nMax) / 2, eC: (eMin + eMax) / 2, scale };
}
function toXY(v, p) {  // NED -> canvas: east to the right, north up
  return [canvas.width / 2 + (p[1] - v.eC) * v.scale, canvas.height / 2 - (p[0] - v.nC) * v.scale];
}
function ellipseNE(v, center, Q, color, alpha) {
  // the set's shadow on the N-E plane is E(c_ne, Q_ne) (top-left 2x2 block of Q)
  const a = Q[0][0], b = Q[0][1], d = Q[1][1];
  const tr = (a + d) / 2, det = Math.sqrt(Math.max(((a - d) / 2) ** 2 + b * b, 0));
  const l1 = Math.max(tr + det, 0), l2 = Math.max(tr - det, 0);
  const ang = 0.5 * Math.atan2(2 * b, a - d);  // major axis angle from north toward east
  const [x, y] = toXY(v, center);
  // major axis (cos ang, sin ang) in (north, east) is (sin ang, -cos ang) on the canvas
  const rot = Math.atan2(-Math.cos(ang), Math.sin(ang));
  ctx.save();
  ctx.beginPath();
  ctx.ellipse(x, y, Math.max(Math.sqrt(l1) * v.scale, 0.5), Math.max(Math.sqrt(l2) * v.scale, 0.5),
              rot, 0, 2 * Math.PI);
  ctx.globalAlpha = alpha;
  ctx.strokeStyle = color;
  ctx.lineWidth = 1.5;
  ctx.stroke();
  ctx.restore();
}
function halfspaceLine(v, normal, offset, pDown) {
  // a . p = b at our altitude: a_n n + a_e e = b - a_d d, drawn across the map
  const an = normal[0], ae = normal[1];
  const rhs = offset - normal[2] * pDown;
  const nrm = Math.hypot(an, ae);
  if (nrm < 1e-6) return;
  const foot = [an * rhs / (nrm * nrm), ae * rhs / (nrm * nrm), pDown];
  const dir = [-ae / nrm, an / nrm];
  const L = 2000;
  const p1 = toXY(v, [foot[0] + dir[0] * L, foot[1] + dir[1] * L]);
  const p2 = toXY(v, [foot[0] - dir[0] * L, foot[1] - dir[1] * L]);
  ctx.beginPath(); ctx.moveTo(p1[0], p1[1]); ctx.lineTo(p2[0], p2[1]);
  ctx.strokeStyle = "#c6f"; ctx.globalAlpha = 0.7; ctx.lineWidth = 1; ctx.stroke();
  ctx.globalAlpha = 1;
}
function dot(v, p, color, r, label) {
  const [x, y] = toXY(v, p);
  ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.fillStyle = color; ctx.fill();
  if (label) { ctx.fillStyle = "#ccc"; ctx.fillText(label, x + r + 3, y - r); }
}
function trail(v, pts, color) {
  if (pts.length < 2) return;
  ctx.beginPath();
  pts.forEach((p, i) => { const [x, y] = toXY(v, p); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
  ctx.strokeStyle = color; ctx.globalAlpha = 0.5; ctx.lineWidth = 1; ctx.stroke(); ctx.globalAlpha = 1;
}
function draw() {
  const v = view();
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.font = "12px system-ui";
  // grid every 10 m
  ctx.strokeStyle = "#2a2e36"; ctx.lineWidth = 1;
  const step = 10 * v.scale, [x0, y0] = toXY(v, [0, 0]);
  for (let x = x0 % step; x < canvas.width; x += step) { ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, canvas.height); ctx.stroke(); }
  for (let y = y0 % step; y < canvas.height; y += step) { ctx.beginPath(); ctx.moveTo(0, y); ctx.lineTo(canvas.width, y); ctx.stroke(); }
  ctx.fillStyle = "#888"; ctx.fillText("N \u2191  E \u2192  (grid 10 m)", 8, 16);
  const s = state.snap;
  Object.entries(state.trails).forEach(([sysid, pts]) => trail(v, pts, sysid === String(s && s.own.sysid) ? "#4cf" : "#f55"));
  if (s) {
    const nSteps = Math.max(...s.horizon.map((h) => h.plan_index), 1);
    s.horizon.forEach((h) => ellipseNE(v, h.center_ned_m, h.shape_m2, "#f90", 0.25 + 0.75 * (1 - (h.plan_index - 1) / nSteps)));
    // each intruder's first active half-space (the one the next command must respect)
    s.horizon.filter((h) => h.plan_index === 1 && h.halfspace_normal)
      .forEach((h) => halfspaceLine(v, h.halfspace_normal, h.halfspace_offset_m, s.own.pos_ned_m[2]));
    const first = s.horizon.length ? s.horizon[0].sysid : null;
    const plan = s.horizon.filter((h) => h.sysid === first && h.plan_pos_ned_m).map((h) => h.plan_pos_ned_m);
    if (plan.length) trail(v, [s.own_predicted_pos_ned_m || s.own.pos_ned_m, ...plan], "#6f6");
    else if (s.command_pos_ned_m) trail(v, [s.own.pos_ned_m, s.command_pos_ned_m], "#6f6");
    dot(v, s.goal_ned_m, "#ff0", 5, "goal");
    s.intruders.forEach((m) => dot(v, m.pos_ned_m, "#f55", 5, "intruder " + m.sysid + " (" + fmt(m.age_s * 1e3, 0) + " ms old)"));
    dot(v, s.own.pos_ned_m, "#4cf", 5, "controlled " + s.own.sysid);
  } else {
    state.vehicles.forEach((veh) => veh.pos_ned_m && dot(v, veh.pos_ned_m, veh.role === "intruder" ? "#f55" : "#4cf", 5, "sysid " + veh.sysid));
  }
}

// ---------------------------------------------------------------- data
function onSnapshot(snap) {
  state.snap = snap;
  const add = (m) => {
    const t = (state.trails[m.sysid] = state.trails[m.sysid] || []);
    t.push(m.pos_ned_m); if (t.length > 600) t.shift();
  };
  add(snap.own); snap.intruders.forEach(add);
  $("status").textContent = snap.status;
  $("step").textContent = String(snap.step);
  const f = snap.frame;
  $("frame").textContent = f ? f.origin.lat_deg.toFixed(7) + ", " + f.origin.lon_deg.toFixed(7) + ", " +
    fmt(f.origin.alt_amsl_m) + " m (" + f.source + (f.owner_sysid ? " of " + f.owner_sysid : "") + ")" : "-";
  if (snap.intruders.length) {  // the nearest intruder
    const d = Math.min(...snap.intruders.map((i) => Math.hypot(...snap.own.pos_ned_m.map((x, k) => x - i.pos_ned_m[k]))));
    $("separation").textContent = fmt(d) + " / " + fmt(state.mission && state.mission.metrics.min_separation_m) + " m";
  }
  $("solver").dataset.last = fmt(snap.solve_time_ms);
  draw();
}
function follow(id) {
  if (state.source) state.source.close();
  state.missionId = id; state.snap = null; state.trails = {};
  if (!id) return;
  state.source = events("/missions/" + encodeURIComponent(id) + "/events", {
    snapshot: onSnapshot,
    progress: (p) => { $("reason").textContent = p.text; },
    end: (m) => { showMission(m); return false; },
  });
  api("GET", "/missions/" + id + "/predictions").then(onSnapshot).catch(() => {});
}
// Server-Sent Events read with fetch, not EventSource: EventSource cannot send the token
// (reads need it when the service has one). handlers: event name -> fn(data); a handler
// returning false ends the stream. Reconnects after 2 s until closed or ended.
function events(path, handlers) {
  const ctl = new AbortController();
  let open = true;
  const close = () => { open = false; ctl.abort(); };
  (async () => {
    while (open) {
      try {
        const r = await fetch(path, { headers: headers(false), signal: ctl.signal });
        if (!r.ok) throw new Error(r.status + " " + r.statusText);
        const reader = r.body.getReader();
        const dec = new TextDecoder();
        let buf = "";
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buf = (buf + dec.decode(value, { stream: true })).replace(/\r\n/g, "\n");
          let cut;
          while ((cut = buf.indexOf("\n\n")) >= 0) {
            const block = buf.slice(0, cut);
            buf = buf.slice(cut + 2);
            let name = "message", data = "";
            for (const line of block.split("\n")) {
              if (line.startsWith("event:")) name = line.slice(6).trim();
              else if (line.startsWith("data:")) data += line.slice(5).trim();
            }
            const fn = handlers[name];
            if (fn && data && fn(JSON.parse(data)) === false) { close(); return; }
          }
        }
      } catch (e) {
        if (!open) return;
      }
      await new Promise((res) => setTimeout(res, 2000));
    }
  })();
  return { close };
}
function showMission(m) {
  state.mission = m;
  $("status").textContent = m.status;
  $("reason").textContent = m.reason || "-";
  const mt = m.metrics;
  $("step").textContent = String(mt.step);
  $("solver").textContent = ($("solver").dataset.last || "-") + " / " + fmt(mt.solve_ms_median) + " / " + fmt(mt.solve_ms_p99) + " ms";
  $("infeasible").textContent = String(mt.infeasible_steps);
}
async function refresh() {
  try {
    const missions = await api("GET", "/missions");
    const sel = $("mission-select");
    const ids = missions.map((m) => m.id);
    if (sel.options.length !== ids.length) {
      sel.innerHTML = "";
      missions.forEach((m) => { const o = document.createElement("option"); o.value = m.id; o.textContent = m.id + " " + m.kind; sel.appendChild(o); });
    }
    const active = missions.filter((m) => m.status === "pending" || m.status === "running").map((m) => m.id);
    if (!state.missionId || (active.length && !active.includes(state.missionId))) {
      const pick = active.length ? active[active.length - 1] : ids[ids.length - 1];
      if (pick && pick !== state.missionId) follow(pick);
    }
    if (state.missionId) {
      sel.value = state.missionId;
      const m = missions.find((x) => x.id === state.missionId);
      if (m) showMission(m);
    }
    state.vehicles = await api("GET", "/vehicles");
    state.link = await api("GET", "/link");
    const body = $("delays").querySelector("tbody");
    body.innerHTML = "";
    state.vehicles.forEach((veh) => {
      const cfg = (state.link.per_sysid[veh.sysid] || state.link.configured);
      const tr = document.createElement("tr");
      tr.innerHTML = "<td>" + veh.sysid + (veh.role ? " " + veh.role : "") + "</td><td>" +
        fmt(cfg.uplink_ms, 0) + " \u2191 / " + fmt(cfg.downlink_ms, 0) + " \u2193</td><td>" +
        fmt(veh.uplink_ms, 0) + " \u2191 / " + fmt(veh.downlink_ms, 0) + " \u2193</td>";
      body.appendChild(tr);
    });
    if (!state.snap) draw();
  } catch (e) { say(e.message); }
}

$("mission-select").addEventListener("change", (e) => follow(e.target.value));
$("start").addEventListener("click", async () => {
  try {
    const m = await api("POST", "/missions", { kind: "avoidance", controlled_sysid: Number($("controlled").value),
                                               intruder_sysids: [Number($("intruder").value)] });
    say("started " + m.id); follow(m.id); showMission(m);
  } catch (e) { say(e.message); }
});
$("stop").addEventListener("click", async () => {
  if (!state.missionId) return;
  say("stopping " + state.missionId + " ...");
  try { const m = await api("POST", "/missions/" + state.missionId + "/stop"); showMission(m); say(m.id + " " + m.status); }
  catch (e) { say(e.message); }
});
$("apply-link").addEventListener("click", async () => {
  try {
    const r = await api("PUT", "/link", { uplink_ms: Number($("up").value), downlink_ms: Number($("down").value),
                                          jitter_ms: Number($("jitter").value) });
    say("delays applied: " + r.applied.map((a) => a.sysid + (a.simulated ? " (SIM_* set)" : " (bounds only)")).join(", "));
  } catch (e) { say(e.message); }
});
$("token").value = localStorage.getItem("delaygcs-token") || "";
$("token").addEventListener("change", () => localStorage.setItem("delaygcs-token", $("token").value));
refresh();
setInterval(refresh, 1000);
