// corral teleop page: log in, drive over one WebSocket, show the camera and the HUD.
// Frames arrive as binary messages [u32 LE n][n bytes of JSON][image bytes]; inputs leave as
// small JSON text messages. Every value reaches the page through textContent, never as markup.
"use strict";

const $ = (id) => document.getElementById(id);
let ws = null;
let framesSeen = 0;
let ended = false;
let nextId = 0;
const sentAt = new Map(); // input id -> performance.now() when sent
const keyLatencies = []; // last key -> frame latencies, ms
let thresholdMs = 100;
const held = new Set(); // KeyboardEvent.code values held down

function send(message) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message));
}

// ---- login -------------------------------------------------------------------------------

$("login-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const operator = $("operator").value.trim();
  const token = $("token").value;
  if (!operator) return;
  connect(operator, token);
});

$("again").addEventListener("click", () => location.reload());

function showLogin(error) {
  $("login").hidden = false;
  $("teleop").hidden = true;
  $("login-button").disabled = false;
  $("login-error").textContent = error || "";
}

function connect(operator, token) {
  $("login-button").disabled = true;
  $("login-error").textContent = "connecting…";
  framesSeen = 0;
  ended = false;
  const scheme = location.protocol === "https:" ? "wss://" : "ws://";
  ws = new WebSocket(scheme + location.host + "/ws");
  ws.binaryType = "arraybuffer";
  ws.onopen = () => {
    send({ t: "login", operator: operator, token: token });
    $("login-error").textContent = "joining…";
  };
  ws.onmessage = (e) => {
    if (typeof e.data === "string") onNotice(e.data);
    else onFrame(e.data);
  };
  ws.onclose = () => {
    releaseAll(false);
    if (framesSeen === 0 && !ended) {
      const shown = $("login-error").textContent;
      const pending = shown === "connecting…" || shown === "joining…" || shown === "";
      showLogin(pending ? "the gateway closed the connection" : shown);
      return;
    }
    // After an "end" notice its message stays: the close that follows it says nothing more.
    if (!ended) $("connection").textContent = "disconnected";
    $("again").hidden = false;
    document.body.dataset.state = "closed";
  };
}

function onNotice(text) {
  let m;
  try { m = JSON.parse(text); } catch (_) { return; }
  if (m.t === "error") {
    if (framesSeen === 0) showLogin(m.message);
    else $("connection").textContent = "error: " + m.message;
  } else if (m.t === "end") {
    ended = true;
    $("connection").textContent = m.message;
  }
}

// ---- frames ------------------------------------------------------------------------------

function onFrame(buffer) {
  const view = new DataView(buffer);
  if (buffer.byteLength < 4) return;
  const n = view.getUint32(0, true);
  if (4 + n > buffer.byteLength) return;
  let head;
  try { head = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, n))); } catch (_) { return; }
  if (framesSeen === 0) {
    $("login").hidden = true;
    $("teleop").hidden = false;
    $("token").value = "";
    // Keys now drive the robot: nothing may keep the focus of the hidden form.
    if (document.activeElement instanceof HTMLElement) document.activeElement.blur();
  }
  framesSeen += 1;
  document.body.dataset.frames = String(framesSeen);
  const hud = head.hud || {};
  if (typeof hud.latency_threshold_ms === "number" && hud.latency_threshold_ms > 0) thresholdMs = hud.latency_threshold_ms;
  const arrived = performance.now();
  // `acked`: the highest input id whose effect this frame shows; every earlier one is shown too.
  if (typeof head.acked === "number") {
    for (const [id, t] of sentAt) {
      if (id <= head.acked) {
        sentAt.delete(id);
        keyLatencies.push(arrived - t);
        if (keyLatencies.length > 50) keyLatencies.shift();
      }
    }
  }
  // Forget inputs that no frame will ever ack (commands, keys without effect).
  for (const [id, t] of sentAt) if (arrived - t > 5000) sentAt.delete(id);
  showHud(hud);
  if (head.image) drawImage(head.image, new Uint8Array(buffer, 4 + n));
  else {
    $("camera").hidden = true;
    $("no-camera").hidden = false;
  }
}

// Latest wins: while one image decodes, only the newest waiting one is kept.
let decoding = false;
let waiting = null;

function drawImage(meta, bytes) {
  if (decoding) { waiting = [meta, bytes]; return; }
  decoding = true;
  const canvas = $("camera");
  canvas.hidden = false;
  $("no-camera").hidden = true;
  if (canvas.width !== meta.width || canvas.height !== meta.height) {
    canvas.width = meta.width;
    canvas.height = meta.height;
  }
  const ctx = canvas.getContext("2d");
  const done = () => {
    decoding = false;
    if (waiting) { const [m, b] = waiting; waiting = null; drawImage(m, b); }
  };
  if (meta.kind === "rgb8") {
    const rgba = new Uint8ClampedArray(meta.width * meta.height * 4);
    for (let i = 0, j = 0; i + 2 < bytes.length && j < rgba.length; i += 3, j += 4) {
      rgba[j] = bytes[i]; rgba[j + 1] = bytes[i + 1]; rgba[j + 2] = bytes[i + 2]; rgba[j + 3] = 255;
    }
    ctx.putImageData(new ImageData(rgba, meta.width, meta.height), 0, 0);
    done();
    return;
  }
  createImageBitmap(new Blob([bytes], { type: "image/png" }))
    .then((bitmap) => { ctx.drawImage(bitmap, 0, 0); bitmap.close(); })
    .catch(() => {})
    .finally(done);
}

function clock(s) {
  if (typeof s !== "number") return "–";
  const neg = s < 0;
  s = Math.abs(s);
  const m = Math.floor(s / 60);
  const rest = (s - m * 60).toFixed(1).padStart(4, "0");
  return (neg ? "-" : "") + m + ":" + rest;
}

function ms(x) { return typeof x === "number" ? x.toFixed(1) + " ms" : "–"; }

function median(values) {
  if (values.length === 0) return null;
  const v = [...values].sort((a, b) => a - b);
  return v[Math.floor((v.length - 1) / 2)];
}

let legendKey = "";

function showHud(h) {
  $("instruction").textContent = h.instruction || "";
  $("operator-id").textContent = h.operator_id || "";
  $("task").textContent = (h.task_id || "") + (h.embodiment ? " on " + h.embodiment : "");
  $("phase").textContent = h.phase || "";
  $("phase").className = h.phase || "";
  document.body.dataset.phase = h.phase || "";
  $("episode").textContent = h.episode_id
    ? "#" + (h.episode_index + 1) + " (" + h.episodes_recorded + " recorded)"
    : h.episodes_recorded + " recorded";
  $("episode-time").textContent = clock(h.episode_time_s);
  $("step").textContent = typeof h.step === "number" ? String(h.step) : "–";
  $("session-left").textContent = clock(h.session_left_s);
  $("warning").textContent = h.warning || "";
  $("rtt").textContent = ms(h.rtt_ms) + (typeof h.rtt_p50_ms === "number" ? " (p50 " + ms(h.rtt_p50_ms) + ")" : "");
  const keyLast = keyLatencies.length ? keyLatencies[keyLatencies.length - 1] : null;
  const keyMedian = median(keyLatencies);
  $("key-latency").textContent = ms(keyLast) + (keyMedian !== null ? " (p50 " + ms(keyMedian) + ")" : "");
  const slow = Boolean(h.latency_warning) || (keyMedian !== null && keyMedian > thresholdMs);
  $("rtt").className = slow ? "warn" : "";
  $("key-latency").className = slow ? "warn" : "";
  $("latency-warning").hidden = !slow;
  $("latency-warning").textContent = slow ? "latency above " + thresholdMs.toFixed(0) + " ms: motion will feel late" : "";
  $("success").textContent = h.success ? "yes" : "no";
  $("success").className = h.success ? "yes" : "";
  $("outcome").textContent = (h.last_outcome || "–") + (h.clipped ? " · clipped to bounds" : "");
  const legend = JSON.stringify(h.legend || []);
  if (legend !== legendKey) {
    legendKey = legend;
    const body = $("legend").tBodies[0];
    body.replaceChildren();
    for (const [keys, what] of h.legend || []) {
      const tr = body.insertRow();
      tr.insertCell().textContent = keys;
      tr.insertCell().textContent = what;
    }
  }
}

// ---- keyboard: real presses and releases; focus loss releases everything -----------------

function driving(e) {
  return !$("teleop").hidden && !(e.target instanceof HTMLInputElement) && !e.ctrlKey && !e.metaKey && !e.altKey;
}

document.addEventListener("keydown", (e) => {
  if (!driving(e)) return;
  e.preventDefault();
  if (e.repeat || held.has(e.code)) return; // the gateway knows it is held until keyup
  held.add(e.code);
  const id = ++nextId;
  sentAt.set(id, performance.now());
  send({ t: "key", key: e.code, down: true, id: id });
});

document.addEventListener("keyup", (e) => {
  if (!held.has(e.code)) return;
  e.preventDefault();
  held.delete(e.code);
  const id = ++nextId;
  sentAt.set(id, performance.now());
  send({ t: "key", key: e.code, down: false, id: id });
});

function releaseAll(notify) {
  held.clear();
  lastPad = "";
  if (notify) send({ t: "release" });
}

window.addEventListener("blur", () => releaseAll(true));
document.addEventListener("visibilitychange", () => { if (document.hidden) releaseAll(true); });

for (const b of document.querySelectorAll("#commands button")) {
  b.addEventListener("click", (e) => {
    send({ t: "cmd", cmd: b.dataset.cmd });
    e.currentTarget.blur(); // Space and Enter drive the robot, not the last button clicked
  });
}

// ---- gamepad: polled every animation frame, sent when it changes -------------------------

let lastPad = "";

function pollPad() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  const pad = Array.from(pads || []).find((p) => p && p.connected);
  if (pad) {
    const axis = (i) => Math.round((pad.axes[i] || 0) * 1000) / 1000;
    const trigger = (i) => Math.round(((pad.buttons[i] && pad.buttons[i].value) || 0) * 1000) / 1000;
    // The Gamepad API's sticks are down-positive in y; the gateway's are up-positive.
    const axes = [axis(0), -axis(1), axis(2), -axis(3), trigger(6), trigger(7)];
    const buttons = [];
    pad.buttons.forEach((b, i) => { if (b.pressed && i !== 6 && i !== 7) buttons.push(i); });
    const message = { t: "pad", axes: axes, buttons: buttons };
    const key = JSON.stringify(message);
    if (key !== lastPad && !document.hidden) {
      lastPad = key;
      send(message);
    }
    $("pad").textContent = pad.id.slice(0, 40) + (pad.mapping === "standard" ? "" : " (non-standard mapping)");
  } else if (lastPad !== "") {
    lastPad = "";
    send({ t: "pad", axes: [0, 0, 0, 0, 0, 0], buttons: [] });
    $("pad").textContent = "none";
  }
  requestAnimationFrame(pollPad);
}
requestAnimationFrame(pollPad);
