// The input worker: owns the /ws/control websocket so that input keeps flowing at 30 Hz even when
// the page's main thread is starved by the 3D view (headless Chromium with software rendering ran
// main-thread timers at 3.6/s instead of 20/s).
//
// Page -> worker (postMessage):
//   {kind: "connect", url}                          open (and keep open) the socket at `url`
//   {kind: "tick", t, source, axes, takeover}       the input as read at epoch-ms time `t`
// Worker -> page:
//   {kind: "ws", open, attempt}                     socket opened / closed (attempt = reconnects)
//   {kind: "server", msg}                           a parsed `state` / `error` / `pong` frame
//   {kind: "rtt", ms, server_time}                  round trip of the last ping
//   {kind: "stats", sent, seq, age_ms}              every 250 ms
//
// The rule for age_ms (see docs/api.md): every main-thread tick (gamepad poll in
// requestAnimationFrame and in a 33 ms interval; every keyboard event) posts the input as it
// reads it, stamped with performance.timeOrigin + performance.now(). A tick whose values differ
// from the last one is a new sample: seq + 1, sent at once. A tick with the same values only
// confirms them: it moves the sample time forward without a new seq. Every message carries
// age_ms = send time - the time of the latest tick that confirmed its values. The keyboard
// state only changes on events, so a tick is its heartbeat; a gamepad is read at each tick. If
// the main thread stalls, ticks stop, age_ms grows and the server's dead-man (250 ms) hands
// control to the agent.
"use strict";

const RESEND_MS = 1000 / 30;     // re-send the latest sample at 30 Hz
const MIN_GAP_MS = 15;           // never more than ~66 input frames/s (server closes at > 200/s)
const PING_MS = 2000;
const STATS_MS = 250;
const MAX_BUFFERED = 4096;       // skip re-sends while the socket is backed up
const BACKOFF_MIN_MS = 250;
const BACKOFF_MAX_MS = 5000;

const now = () => performance.timeOrigin + performance.now();

let url = null;
let ws = null;
let wsOpen = false;
let attempt = 0;
let backoff = BACKOFF_MIN_MS;
let reconnectTimer = null;

let latest = null;        // {source, axes, takeover}
let sampleTime = 0;       // epoch ms of the latest tick that confirmed `latest`
let seq = 0;
let sent = 0;
let lastSendAt = 0;
let lastAge = null;
let pendingTimer = null;  // a new sample waiting for MIN_GAP_MS

function sameInput(a, b) {
  if (!a || !b || a.source !== b.source || a.takeover !== b.takeover) return false;
  for (let i = 0; i < 4; i++) if (a.axes[i] !== b.axes[i]) return false;
  return true;
}

function sanitize(msg) {
  const axes = [0, 0, 0, 0];
  for (let i = 0; i < 4; i++) {
    const v = Number(msg.axes && msg.axes[i]);
    // Three decimals keep frames small and stop stick noise from counting as new samples.
    axes[i] = Number.isFinite(v) ? Math.round(Math.max(-1, Math.min(1, v)) * 1000) / 1000 : 0;
    if (Object.is(axes[i], -0)) axes[i] = 0;
  }
  return {
    source: msg.source === "gamepad" ? "gamepad" : "keyboard",
    axes,
    takeover: Boolean(msg.takeover),
  };
}

function sendInput() {
  if (!wsOpen || !latest) return;
  const t = now();
  const age = Math.max(0, Math.round((t - sampleTime) * 10) / 10);
  ws.send(JSON.stringify({
    type: "input", seq, axes: latest.axes, takeover: latest.takeover,
    source: latest.source, age_ms: age,
  }));
  sent += 1;
  lastSendAt = t;
  lastAge = age;
}

function sendSoon() {
  if (pendingTimer !== null) return;
  const wait = MIN_GAP_MS - (now() - lastSendAt);
  if (wait <= 0) { sendInput(); return; }
  pendingTimer = setTimeout(() => { pendingTimer = null; sendInput(); }, wait);
}

function onTick(msg) {
  const input = sanitize(msg);
  const t = Number(msg.t);
  const stamp = Number.isFinite(t) ? Math.min(t, now()) : now();
  if (!sameInput(input, latest)) {
    latest = input;
    seq += 1;
    sampleTime = stamp;
    sendSoon();
  } else if (stamp > sampleTime) {
    sampleTime = stamp;
  }
}

function resendLatest() {
  if (!wsOpen || !latest || pendingTimer !== null) return;
  if (now() - lastSendAt < MIN_GAP_MS) return;   // a new sample went out just now
  if (ws.bufferedAmount > MAX_BUFFERED) return;
  sendInput();
}

function ping() {
  if (wsOpen) ws.send(JSON.stringify({ type: "ping", t: now() }));
}

function onServerFrame(ev) {
  let msg;
  try { msg = JSON.parse(ev.data); } catch (_) { return; }
  if (!msg || typeof msg !== "object") return;
  if (msg.type === "pong") {
    const t = Number(msg.t);
    if (Number.isFinite(t)) postMessage({ kind: "rtt", ms: now() - t, server_time: msg.server_time });
  }
  postMessage({ kind: "server", msg });
}

function connect() {
  reconnectTimer = null;
  if (!url) return;
  try {
    ws = new WebSocket(url);
  } catch (_) {
    scheduleReconnect();
    return;
  }
  ws.onopen = () => {
    wsOpen = true;
    backoff = BACKOFF_MIN_MS;
    postMessage({ kind: "ws", open: true, attempt });
    sendInput();
    ping();
  };
  ws.onmessage = onServerFrame;
  ws.onclose = () => {
    const was = wsOpen;
    wsOpen = false;
    ws = null;
    if (was) postMessage({ kind: "ws", open: false, attempt });
    scheduleReconnect();
  };
  ws.onerror = () => {};  // onclose follows
}

function scheduleReconnect() {
  if (reconnectTimer !== null) return;
  attempt += 1;
  postMessage({ kind: "ws", open: false, attempt });
  const jitter = 0.8 + 0.4 * Math.random();
  reconnectTimer = setTimeout(connect, backoff * jitter);
  backoff = Math.min(BACKOFF_MAX_MS, backoff * 2);
}

self.onmessage = (ev) => {
  const msg = ev.data || {};
  if (msg.kind === "tick") onTick(msg);
  else if (msg.kind === "connect" && typeof msg.url === "string" && url === null) {
    url = msg.url;
    connect();
  }
};

setInterval(resendLatest, RESEND_MS);
setInterval(ping, PING_MS);
setInterval(() => postMessage({ kind: "stats", sent, seq, age_ms: lastAge }), STATS_MS);
