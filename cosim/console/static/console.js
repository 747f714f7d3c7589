// cosim console: server-sent events -> rolling canvas plots, run state, safety, tunable parameters.
"use strict";
const token = document.body.dataset.token;
const q = (path) => path + (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token);
const $ = (id) => document.getElementById(id);
let info = null;
const series = [];   // per signal: {name, t: [], v: [], canvas}
let latestTime = null;
let dirty = false;
let received = 0;
let drawn = 0;    // stream messages taken in (the browser test reads it)

function fmt(x, digits = 6) {
  if (x === null || x === undefined) return "-";
  if (typeof x !== "number") return String(x);
  return Number(x.toPrecision(digits)).toString();
}

async function post(path, body) {
  const r = await fetch(q(path), {method: "POST", headers: {"Content-Type": "application/json"},
                                  body: JSON.stringify(body)});
  return r.json();
}

// DOM writes only when the text changes: every write costs the page a style and layout pass
function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

function message(text, ok) {
  const m = $("message");
  m.textContent = text;
  m.className = ok ? "ok" : "error";
}

function buildPlots() {
  const box = $("plots");
  for (const name of info.signals) {
    const div = document.createElement("div");
    div.className = "plot";
    const label = document.createElement("div");
    label.className = "label";
    const unit = info.units[name];
    label.textContent = name + (unit ? " [" + unit + "]" : "");
    const canvas = document.createElement("canvas");
    canvas.dataset.signal = name;
    div.append(label, canvas);
    box.append(div);
    series.push({name, t: [], v: [], canvas, label});
  }
}

function buildParams() {
  const body = $("params").querySelector("tbody");
  for (const p of info.params) {
    const tr = document.createElement("tr");
    tr.dataset.name = p.name;
    const bounds = "[" + (p.min === null ? "-inf" : fmt(p.min)) + ", " + (p.max === null ? "inf" : fmt(p.max)) + "]";
    tr.innerHTML = `<td title=""></td><td class="current">-</td><td></td><td></td>
      <td><input type="text" inputmode="decimal"></td><td><button>Set</button></td>`;
    tr.children[0].textContent = p.name;
    tr.children[0].title = p.description || "";
    tr.children[2].textContent = p.unit;
    tr.children[3].textContent = bounds;
    const input = tr.querySelector("input");
    const send = async () => {
      const text = input.value.trim();
      const value = Number(text);
      if (text === "" || !Number.isFinite(value)) { message(p.name + ": " + JSON.stringify(text) + " is not a finite number", false); return; }
      const answer = await post("/api/set", {name: p.name, value});
      if (answer.ok) message(p.name + " = " + fmt(answer.event.new) + " from t = " + fmt(answer.event.time) + " s", true);
      else message(answer.error, false);
    };
    tr.querySelector("button").addEventListener("click", send);
    input.addEventListener("keydown", (e) => { if (e.key === "Enter") send(); });
    body.append(tr);
  }
}

function decodeRows(text) {
  // little-endian float64: time, then one value per signal, row after row
  const bytes = Uint8Array.from(atob(text), (c) => c.charCodeAt(0));
  return new Float64Array(bytes.buffer);
}

function take(data) {
  received += 1;
  const flat = decodeRows(data.rows), width = data.width;
  for (let r = 0; r + width <= flat.length; r += width) {
    const t = flat[r];
    for (let i = 0; i < series.length; i++) {
      const v = flat[r + 1 + i];
      series[i].t.push(t); series[i].v.push(Number.isFinite(v) ? v : null);
    }
    latestTime = t;
  }
  if (latestTime !== null) {
    const from = latestTime - info.window;
    for (const s of series) {
      let k = 0;
      while (k < s.t.length && s.t[k] < from) k++;
      if (k) { s.t.splice(0, k); s.v.splice(0, k); }
    }
  }
  const st = data.state;
  setText($("state"), st.state + (st.error ? ": " + st.error : ""));
  setText($("time"), fmt(st.time, 5));
  setText($("rtf"), fmt(st.rtf, 2));
  setText($("overruns"), st.real_time ? String(st.overruns) : "- (not paced)");
  showSafety(st);
  if (data.params) {  // sent when they change
    for (const tr of $("params").querySelectorAll("tbody tr")) {
      const v = data.params[tr.dataset.name];
      if (v !== undefined) setText(tr.querySelector(".current"), fmt(v));
    }
  }
  const events = $("events");
  if (data.events) {
    events.innerHTML = "";
    for (const e of data.events) {
      const li = document.createElement("li");
      li.textContent = `t=${fmt(e.time)} s ${e.model}.${e.variable} ${e.action} ${fmt(e.old)} -> ${fmt(e.new)} (${e.source})`;
      events.append(li);
    }
  }
  dirty = true;
}

let safetyShown = "";

function showSafety(st) {
  const signature = JSON.stringify([st.safety, st.faults]);
  if (signature === safetyShown) return;
  safetyShown = signature;
  const box = $("safety"), text = $("safety-text"), list = $("latched");
  const faultColumns = Object.entries(st.faults || {}).filter(([, v]) => v);
  let bad = faultColumns.length > 0;
  const parts = [];
  for (const m of st.safety) {
    parts.push(`${m.unit}: ${m.armed ? "armed" : "not armed"}, fault ${m.fault}`);
    if (m.fault && m.fault !== "NONE") bad = true;
  }
  for (const [name, v] of Object.entries(st.faults || {})) parts.push(`${name} = ${fmt(v)}`);
  if (parts.length) text.textContent = parts.join("; ");
  list.innerHTML = "";
  for (const m of st.safety) for (const r of m.latched) {
    const li = document.createElement("li");
    li.textContent = `latched ${r.fault} at cycle ${r.cycle}: ${r.detail}`;
    list.append(li);
    bad = true;
  }
  box.className = bad ? "fault" : "ok";
}

let sizes = null;  // the canvases' CSS sizes, read again after a resize (reading them forces a layout)
window.addEventListener("resize", () => { sizes = null; dirty = true; });

function draw() {
  if (dirty && latestTime !== null) {
    dirty = false;
    drawn += 1;
    const t1 = latestTime, t0 = t1 - info.window;
    if (sizes === null) sizes = series.map((s) => [s.canvas.clientWidth, s.canvas.clientHeight]);
    for (let k = 0; k < series.length; k++) {
      const s = series[k], c = s.canvas, [w, h] = sizes[k];
      if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
      const g = c.getContext("2d");
      g.clearRect(0, 0, w, h);
      let lo = Infinity, hi = -Infinity;
      for (const v of s.v) if (v !== null) { if (v < lo) lo = v; if (v > hi) hi = v; }
      if (!Number.isFinite(lo)) continue;
      if (hi - lo < 1e-12) { hi += 0.5 * (Math.abs(hi) || 1); lo -= 0.5 * (Math.abs(lo) || 1); }
      const pad = 0.08 * (hi - lo);
      lo -= pad; hi += pad;
      g.strokeStyle = "#ddd"; g.beginPath(); g.moveTo(0, h / 2); g.lineTo(w, h / 2); g.stroke();
      g.strokeStyle = "#1565c0"; g.lineWidth = 1.5; g.beginPath();
      let started = false;
      for (let i = 0; i < s.t.length; i++) {
        const v = s.v[i];
        if (v === null) { started = false; continue; }
        const x = (s.t[i] - t0) / (t1 - t0) * w, y = h - (v - lo) / (hi - lo) * h;
        if (started) g.lineTo(x, y); else { g.moveTo(x, y); started = true; }
      }
      g.stroke();
      g.fillStyle = "#555"; g.font = "11px sans-serif";
      g.fillText(fmt(hi, 4), 4, 12); g.fillText(fmt(lo, 4), 4, h - 4);
      g.fillText("t = " + fmt(t1, 5) + " s", w - 90, 12);
      s.label.dataset.points = s.t.length;
      s.label.dataset.last = s.t.length ? s.t[s.t.length - 1] : "";
    }
  }
  requestAnimationFrame(draw);
}

async function main() {
  info = await (await fetch(q("/api/info"))).json();
  $("title").textContent = "cosim console: " + info.title;
  buildPlots();
  buildParams();
  for (const action of ["pause", "resume", "stop"]) {
    $(action).addEventListener("click", async () => {
      const answer = await post("/api/control", {action});
      message(answer.ok ? action + ": done" : answer.error, answer.ok);
    });
  }
  const stream = new EventSource(q("/api/stream"));
  stream.onmessage = (e) => take(JSON.parse(e.data));
  stream.onerror = () => { if (stream.readyState === EventSource.CLOSED) $("state").textContent += " (disconnected)"; };
  requestAnimationFrame(draw);
}
window.consoleReceived = () => received;
window.consoleDrawn = () => drawn;
main();
