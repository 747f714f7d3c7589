// cosim console: server-sent events -> rolling canvas plots, run state, safety, tunable parameters.
//
// The page often shares the rig PC with a 1 kHz loop, so it is frugal (benchmarks/console_overhead.py
// measures what it costs):
// * a frame is drawn only when new samples have come (at most one per stream message, 25 a second)
//   and the tab is visible: no requestAnimationFrame loop running idle, nothing drawn while hidden;
// * samples go into ring buffers allocated once (Float64Array): no allocation per sample or frame;
// * a series is drawn as at most four points (first, min, max, last) per pixel column, a 1 px line on
//   an opaque canvas; its y range moves only when the data leaves it or shrinks well inside it;
// * text is written only when it changes, the run's clock and counters 4 times a second: every text
//   change costs the page a style, layout and paint pass.
"use strict";
const token = document.body.dataset.token;
const q = (path) => path + (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token);
const $ = (id) => document.getElementById(id);
const CLOCK_PERIOD = 250;  // ms between updates of the run's time, real-time factor and overruns
let info = null;
const series = [];   // per signal: {name, v: Float64Array ring, canvas, g, label, lo, hi, ...}
let times = null;    // the rows' times, a ring shared by the series
let capacity = 0, head = 0, count = 0;  // the ring: the next row goes to head; count rows are kept
let latestTime = null;
let received = 0;    // stream messages taken in (the browser test and the benchmark read these)
let drawn = 0;       // frames drawn
let frameWanted = false;
let lastState = null;
let clockShown = -Infinity;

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
  capacity = 2 * (info.points || 1000) + 16;
  times = new Float64Array(capacity);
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
    const g = canvas.getContext("2d", {alpha: false});
    series.push({name, v: new Float64Array(capacity), canvas, g, label, lo: NaN, hi: NaN,
                 loText: "", hiText: "", w: 0, h: 0});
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

// the stream's rows: base64 of little-endian float64s (time, then one value per signal, row after row),
// decoded into one buffer that grows when a message is longer than any before
let bytes = new Uint8Array(8192);
let floats = new Float64Array(bytes.buffer);

function decodeRows(text) {
  const raw = atob(text), n = raw.length;
  if (n > bytes.length) {
    bytes = new Uint8Array(8 * Math.ceil(2 * n / 8));
    floats = new Float64Array(bytes.buffer);
  }
  for (let i = 0; i < n; i++) bytes[i] = raw.charCodeAt(i);
  return n >> 3;
}

function take(data) {
  received += 1;
  const n = decodeRows(data.rows), width = data.width;
  for (let r = 0; r + width <= n; r += width) {
    const t = floats[r];
    times[head] = t;
    for (let i = 0; i < series.length; i++) series[i].v[head] = floats[r + 1 + i];
    head = (head + 1) % capacity;
    if (count < capacity) count += 1;
    latestTime = t;
  }
  if (latestTime !== null) {  // rows older than the window are dropped
    const from = latestTime - info.window;
    while (count > 0 && times[(head - count + capacity) % capacity] < from) count -= 1;
  }
  lastState = data.state;
  const st = data.state;
  setText($("state"), st.state + (st.error ? ": " + st.error : ""));
  if (data.safety !== undefined || data.faults !== undefined) {  // each sent when it changes
    if (data.safety !== undefined) shownSafety = data.safety;
    if (data.faults !== undefined) shownFaults = data.faults;
    showSafety(shownSafety, shownFaults);
  }
  if (data.params) {  // sent when they change
    for (const tr of $("params").querySelectorAll("tbody tr")) {
      const v = data.params[tr.dataset.name];
      if (v !== undefined) setText(tr.querySelector(".current"), fmt(v));
    }
  }
  if (data.events) {  // sent when there is a new one
    const events = $("events");
    events.innerHTML = "";
    for (const e of data.events) {
      const li = document.createElement("li");
      li.textContent = `t=${fmt(e.time)} s ${e.model}.${e.variable} ${e.action} ${fmt(e.old)} -> ${fmt(e.new)} (${e.source})`;
      events.append(li);
    }
  }
  if (st.state !== "running" && st.state !== "starting") clockShown = -Infinity;  // the final figures now
  wantFrame();
}

let shownSafety = [], shownFaults = {};  // the rig's monitors and the fault columns, as last sent

function showSafety(safety, faults) {
  const box = $("safety"), text = $("safety-text"), list = $("latched");
  const faultColumns = Object.entries(faults).filter(([, v]) => v);
  let bad = faultColumns.length > 0;
  const parts = [];
  for (const m of safety) {
    parts.push(`${m.unit}: ${m.armed ? "armed" : "not armed"}, fault ${m.fault}`);
    if (m.fault && m.fault !== "NONE") bad = true;
  }
  for (const [name, v] of Object.entries(faults)) parts.push(`${name} = ${fmt(v)}`);
  if (parts.length) text.textContent = parts.join("; ");
  list.innerHTML = "";
  for (const m of safety) for (const r of m.latched) {
    const li = document.createElement("li");
    li.textContent = `latched ${r.fault} at cycle ${r.cycle}: ${r.detail}`;
    list.append(li);
    bad = true;
  }
  box.className = bad ? "fault" : "ok";
}

// -- frames ------------------------------------------------------------------------------------------
function wantFrame() {
  if (!frameWanted && document.visibilityState === "visible") {
    frameWanted = true;
    requestAnimationFrame(frame);
  }
}
document.addEventListener("visibilitychange", () => { clockShown = -Infinity; wantFrame(); });

let sized = false;  // the canvases' CSS sizes, read again after a resize (reading them forces a layout)
window.addEventListener("resize", () => { sized = false; wantFrame(); });

function frame(now) {
  frameWanted = false;
  if (document.visibilityState !== "visible") return;  // hidden since the frame was asked for
  if (latestTime !== null) {
    drawn += 1;
    if (!sized) {
      for (const s of series) { s.w = s.canvas.clientWidth; s.h = s.canvas.clientHeight; }
      sized = true;
    }
    const t1 = latestTime, t0 = t1 - info.window;
    for (const s of series) drawSeries(s, t0, t1);
  }
  if (now - clockShown >= CLOCK_PERIOD && lastState !== null) {
    clockShown = now;
    const st = lastState;
    setText($("time"), fmt(st.time, 5));
    setText($("rtf"), fmt(st.rtf, 2));
    setText($("overruns"), st.real_time ? String(st.overruns) : "- (not paced)");
    const newest = count ? String(times[(head - 1 + capacity) % capacity]) : "";
    for (const s of series) {
      if (s.label.dataset.last !== newest) { s.label.dataset.last = newest; s.label.dataset.points = count; }
    }
  }
}

// a y range that holds [lo, hi] with a margin, and stays while the data fills most of it
function fitRange(s, lo, hi) {
  if (hi - lo < 1e-12) { hi += 0.5 * (Math.abs(hi) || 1); lo -= 0.5 * (Math.abs(lo) || 1); }
  if (lo >= s.lo && hi <= s.hi && hi - lo > 0.4 * (s.hi - s.lo)) return;
  const pad = 0.1 * (hi - lo);
  s.lo = lo - pad; s.hi = hi + pad;
  s.loText = fmt(s.lo, 4); s.hiText = fmt(s.hi, 4);
}

// the pixel column being drawn: its x and the first, least, greatest and last y of its points
const col = {x: -1, first: 0, min: 0, max: 0, last: 0, open: false};

function flushColumn(g) {
  if (col.open) g.lineTo(col.x, col.first); else { g.moveTo(col.x, col.first); col.open = true; }
  if (col.min !== col.first || col.max !== col.first) { g.lineTo(col.x, col.min); g.lineTo(col.x, col.max); }
  if (col.last !== col.max) g.lineTo(col.x, col.last);
}

function drawSeries(s, t0, t1) {
  const c = s.canvas, g = s.g, w = s.w, h = s.h, v = s.v;
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  g.fillStyle = "#fff";
  g.fillRect(0, 0, w, h);
  const first = (head - count + capacity) % capacity;
  let lo = Infinity, hi = -Infinity;
  for (let k = 0, j = first; k < count; k++, j = j + 1 === capacity ? 0 : j + 1) {
    const y = v[j];
    if (y < lo) lo = y;
    if (y > hi) hi = y;  // NaN compares false: skipped
  }
  if (!(lo <= hi)) return;
  fitRange(s, lo, hi);
  g.strokeStyle = "#ddd"; g.lineWidth = 1;
  g.beginPath(); g.moveTo(0, h / 2 + 0.5); g.lineTo(w, h / 2 + 0.5); g.stroke();
  // at most first, min, max, last of each pixel column
  const xs = w / (t1 - t0), ys = h / (s.hi - s.lo), top = s.hi;
  g.strokeStyle = "#1565c0";
  g.beginPath();
  col.x = -1; col.open = false;
  for (let k = 0, j = first; k < count; k++, j = j + 1 === capacity ? 0 : j + 1) {
    const value = v[j];
    if (!Number.isFinite(value)) {  // a gap in the line
      if (col.x >= 0) flushColumn(g);
      col.x = -1; col.open = false;
      continue;
    }
    const x = Math.round((times[j] - t0) * xs), y = (top - value) * ys;
    if (x !== col.x) {
      if (col.x >= 0) flushColumn(g);
      col.x = x; col.first = col.min = col.max = col.last = y;
    } else {
      if (y < col.min) col.min = y;
      if (y > col.max) col.max = y;
      col.last = y;
    }
  }
  if (col.x >= 0) flushColumn(g);
  g.stroke();
  g.fillStyle = "#555"; g.font = "11px sans-serif";
  g.fillText(s.hiText, 4, 12); g.fillText(s.loText, 4, h - 4);
}

async function main() {
  for (;;) {  // the run may still be initializing its units: the server answers 503 then
    try {
      const r = await fetch(q("/api/info"));
      if (r.ok) { info = await r.json(); break; }
      setText($("state"), (await r.json()).error || "starting");
    } catch (e) {
      setText($("state"), "no answer from the run");
    }
    await new Promise((done) => setTimeout(done, 500));
  }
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
}
window.consoleReceived = () => received;
window.consoleDrawn = () => drawn;
main();
