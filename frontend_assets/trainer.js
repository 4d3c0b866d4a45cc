// The trainer page: the 3D view (viser, in an iframe), the HUD fed by `state` messages, the
// controls (POST /api/sim/...), and the input sampler. The websocket lives in input_worker.js;
// this thread only reads the gamepad / keyboard and posts each reading there (see docs/api.md).

import { showAccount, whoAmI } from "./account.js";
import { api } from "./http.js";
import { renderProgress } from "./progress.js";

const $ = (id) => document.getElementById(id);

/** For tests: the last state, how many input frames the worker sent, whether its socket is open. */
const T = (window.colTrainer = { state: null, sent: 0, wsOpen: false, rttMs: null, config: null,
  me: null, readonly: false, endShown: undefined, helpShown: 0, beeps: 0 });

// ---------------------------------------------------------------------------------------------
// Input: Gamepad API (standard mapping, Mode 2) or the keyboard.

const DEADZONE = 0.05;
const TICK_MS = 33;          // the interval tick, beside requestAnimationFrame
const MIN_TICK_GAP_MS = 8;   // rAF and the interval can fire together; one reading is enough
const now = () => performance.timeOrigin + performance.now();

/** Zero inside the dead-zone, rescaled outside it so that full stick is still +-1. */
function deadzone(v) {
  if (!Number.isFinite(v)) return 0;
  const a = Math.abs(v);
  if (a <= DEADZONE) return 0;
  return Math.sign(v) * Math.min(1, (a - DEADZONE) / (1 - DEADZONE));
}

/** Mode 2: left x = yaw, left y = throttle (up climbs), right x = roll, right y = pitch (up = forward). */
function readGamepad(gp) {
  const ax = (i) => deadzone(gp.axes.length > i ? gp.axes[i] : 0);
  const btn = (i) => gp.buttons[i];
  const trigger = btn(7) ? btn(7).value > 0.5 : false;
  const rb = btn(5) ? btn(5).pressed : false;
  // axes order sent: [roll, pitch, yaw, throttle]
  return { axes: [ax(2), -ax(3), ax(0), -ax(1)], takeover: trigger || rb };
}

// Physical key positions (event.code): on AZERTY the same keys read Z/S/Q/D.
const KEYS = {
  KeyW: ["throttle", +1], KeyS: ["throttle", -1],
  KeyA: ["yaw", -1], KeyD: ["yaw", +1],
  ArrowUp: ["pitch", +1], ArrowDown: ["pitch", -1],
  ArrowLeft: ["roll", -1], ArrowRight: ["roll", +1],
  Space: ["takeover", 1],
};
// Judgements (Evaluation mode): G = good, B = bad; on a gamepad A (buttons[0]) = good, B = bad.
const LABEL_KEYS = { KeyG: "good", KeyB: "bad" };
const LABEL_BUTTONS = { 0: "good", 1: "bad" };
const AXIS_INDEX = { roll: 0, pitch: 1, yaw: 2, throttle: 3 };
const held = new Set();
let pageFocused = document.hasFocus();

function readKeyboard() {
  const axes = [0, 0, 0, 0];
  let takeover = false;
  for (const code of held) {
    const [name, sign] = KEYS[code];
    if (name === "takeover") takeover = true;
    else axes[AXIS_INDEX[name]] += sign;
  }
  return { axes: axes.map((v) => Math.max(-1, Math.min(1, v))), takeover };
}

/** The gamepad to fly with: the first with the standard mapping, else the first connected. */
function activeGamepad() {
  let pads = [];
  try {
    pads = navigator.getGamepads ? Array.from(navigator.getGamepads()) : [];
  } catch (_) {
    return null;  // e.g. blocked outside a secure context
  }
  pads = pads.filter((p) => p && p.connected);
  return pads.find((p) => p.mapping === "standard") || pads[0] || null;
}

let worker = null;
let lastTick = 0;
let lastInput = null;
let lastPad = null;
const padLabelHeld = {};

// A judgement is POSTed with an idempotency key, so a retry after a lost answer is stored once.
const PAGE_ID = Math.random().toString(36).slice(2, 10);
let labelCount = 0;
async function sendLabel(label) {
  const client_id = `p${PAGE_ID}-${++labelCount}`;
  for (let attempt = 0; attempt < 3; attempt++) {
    try {
      await api("POST", "/api/sim/label", { label, client_id });
      T.labels = (T.labels || 0) + 1;
      const el = $("hud-label");
      if (el) { el.textContent = `${label} (${T.labels} sent)`; el.className = label; }
      return;
    } catch (e) {
      if (attempt === 2) showError(e.message);
      await new Promise((r) => setTimeout(r, 300));
    }
  }
}

function tick(force = false) {
  const t = now();
  if (!force && t - lastTick < MIN_TICK_GAP_MS) return;
  lastTick = t;
  const gp = activeGamepad();
  const keys = readKeyboard();
  let input = { source: "keyboard", ...keys };
  if (gp) {
    // With a gamepad the sticks come from it; Space still takes over, as the page says.
    const pad = readGamepad(gp);
    input = { source: "gamepad", axes: pad.axes, takeover: pad.takeover || keys.takeover };
  }
  if (worker) worker.postMessage({ kind: "tick", t, ...input });
  lastInput = input;
  if (gp && typeof gp.timestamp === "number" && gp.timestamp > 0) notePadAge(performance.now() - gp.timestamp);
  if (gp) {  // judgement buttons: act on the press (edge), not while held
    for (const [i, label] of Object.entries(LABEL_BUTTONS)) {
      const b = gp.buttons[i];
      const down = !!(b && b.pressed);
      if (down && !padLabelHeld[i]) sendLabel(label);
      padLabelHeld[i] = down;
    }
  }
  if ((gp && gp.id) !== (lastPad && lastPad.id)) {
    lastPad = gp;
    renderInputStatus();
  }
}

function frame() {
  tick();
  renderLive();
  if (!$("padcheck").hidden) renderPadCheck();
  requestAnimationFrame(frame);
}

function onKey(ev, down) {
  if (ev.code in LABEL_KEYS) {
    if (down && !ev.repeat && !(ev.ctrlKey || ev.metaKey || ev.altKey)) {
      ev.preventDefault();
      sendLabel(LABEL_KEYS[ev.code]);
    }
    return;
  }
  if (!(ev.code in KEYS)) return;
  // Browser shortcuts (Ctrl/Cmd/Alt + key) are not flying, but a release always counts.
  if (down && (ev.ctrlKey || ev.metaKey || ev.altKey)) return;
  ev.preventDefault();  // no scrolling, no select changes, no button presses by Space
  if (down && ev.repeat) return;
  const had = held.has(ev.code);
  if (down) held.add(ev.code);
  else held.delete(ev.code);
  if (had !== down) tick(true);
}

function releaseAll() {
  held.clear();
  tick(true);
}

function setupInput() {
  window.addEventListener("keydown", (ev) => onKey(ev, true), { capture: true });
  window.addEventListener("keyup", (ev) => onKey(ev, false), { capture: true });
  window.addEventListener("blur", () => { pageFocused = false; releaseAll(); renderInputStatus(); });
  window.addEventListener("focus", () => { pageFocused = true; renderInputStatus(); });
  document.addEventListener("visibilitychange", () => { if (document.hidden) releaseAll(); });
  window.addEventListener("gamepadconnected", () => { tick(true); renderInputStatus(); });
  window.addEventListener("gamepaddisconnected", () => { tick(true); renderInputStatus(); });
  setInterval(() => tick(), TICK_MS);
  requestAnimationFrame(frame);
  tick(true);
}

// ---------------------------------------------------------------------------------------------
// The worker (websocket) and the server's messages.

function startWorker() {
  worker = new Worker(new URL("./input_worker.js", import.meta.url));
  worker.onmessage = (ev) => {
    const m = ev.data || {};
    if (m.kind === "server") onServerMessage(m.msg);
    else if (m.kind === "stats") T.sent = m.sent;
    else if (m.kind === "rtt") { T.rttMs = m.ms; renderLink(); }
    else if (m.kind === "ws") { if (m.open && m.attempt > 0) reloadView(); T.wsOpen = m.open; renderLink(); }
  };
  const proto = location.protocol === "https:" ? "wss" : "ws";
  worker.postMessage({ kind: "connect", url: `${proto}://${location.host}/ws/control` });
}

let lastStateAt = 0;

function onServerMessage(msg) {
  if (msg.type === "state") setState(msg);
  else if (msg.type === "error") showError(`server refused a message: ${msg.error}`);
}

function setState(s) {
  if (!s || typeof s !== "object") return;
  T.state = s;
  lastStateAt = performance.now();
  if (T.firstStateAt == null) T.firstStateAt = lastStateAt;  // for col bench browser: ms since navigation
  renderState(s);
}

// While the socket is down, keep the HUD alive over HTTP.
async function pollWhileClosed() {
  if (!T.wsOpen || performance.now() - lastStateAt > 3000) {
    try { setState(await api("GET", "/api/state")); } catch (_) { /* shown by the stale badge */ }
  }
  $("hud-stale").hidden = performance.now() - lastStateAt < 2000;
}

// ---------------------------------------------------------------------------------------------
// HTTP.


async function post(path, body) {
  try {
    setState(await api("POST", path, body));
  } catch (e) {
    showError(e.message);
    if (T.state) renderState(T.state);  // put the selectors back
  }
}

async function loadConfig() {
  for (let wait = 500; ; wait = Math.min(wait * 2, 5000)) {
    try {
      return await api("GET", "/api/config");
    } catch (e) {
      showError(`waiting for the server (${e.message})`);
      await new Promise((r) => setTimeout(r, wait));
    }
  }
}

function fillSelect(sel, values) {
  sel.replaceChildren(...values.map((v) => new Option(v, v)));
}

// ---------------------------------------------------------------------------------------------
// Confirmation before losing work: a new run always (the policy starts from scratch), a reset or
// a mode change only when it aborts an episode the person has flown (human steps in it). An
// in-page <dialog>, not window.confirm, which would block this thread and so the input ticks.

function confirmAction(text) {
  const dlg = $("confirm");
  $("confirm-text").textContent = text;
  return new Promise((resolve) => {
    const done = (ok) => {
      $("confirm-ok").onclick = $("confirm-cancel").onclick = dlg.oncancel = null;
      if (dlg.open) dlg.close();
      resolve(ok);
    };
    $("confirm-ok").onclick = () => done(true);
    $("confirm-cancel").onclick = () => done(false);
    dlg.oncancel = () => done(false);  // Escape
    dlg.showModal();
    $("confirm-cancel").focus();
  });
}

const flown = () => Boolean(T.state && T.state.human_steps > 0);
const abortText = (what) => `${what} ends this episode, which you have flown for ${T.state.human_steps} steps; ` +
  "it is kept as aborted. Go on?";

function setupControls(config) {
  const click = (id, path, ask) => $(id).addEventListener("click", async (ev) => {
    ev.currentTarget.blur();
    const text = ask ? ask() : null;
    if (text && !(await confirmAction(text))) return;
    post(path);
  });
  click("btn-pause", "/api/sim/pause");
  click("btn-resume", "/api/sim/resume");
  click("btn-reset", "/api/sim/reset", () => (flown() ? abortText("A reset") : null));
  click("btn-new-run", "/api/sim/new-run", () => "Start a new run? The agent starts again from an untrained " +
    "policy; this run stays in the store (dashboard, CSV).");
  // the label words come from the server's vocabulary (col_core/vocab.py, /api/config)
  for (const label of (config.vocabularies && config.vocabularies.labels) || ["good", "bad"]) {
    const b = $(`btn-${label}`);
    if (b) b.addEventListener("click", (ev) => { ev.currentTarget.blur(); sendLabel(label); });
  }
  const modeSel = $("mode-select");
  const swSel = $("switching-select");
  fillSelect(modeSel, config.modes || []);
  fillSelect(swSel, config.switching || []);
  // Blur after a change so that the arrow keys fly the drone instead of changing the option.
  const change = (sel, path, key) => sel.addEventListener("change", async () => {
    sel.blur();
    sel.dataset.pending = "1";  // state messages sent before the POST must not flip it back
    try {
      if (key === "mode" && flown() && !(await confirmAction(abortText(`Switching to ${sel.value}`)))) return;
      await post(path, { [key]: sel.value });
    } finally {
      delete sel.dataset.pending;
      if (T.state) renderState(T.state);  // a refused change goes back to the server's value
    }
  });
  change(modeSel, "/api/sim/mode", "mode");
  const rate = $("request-rate");
  rate.addEventListener("change", () => {
    rate.blur();
    const v = Number(rate.value);
    if (Number.isFinite(v) && v > 0 && v < 1) post("/api/sim/request-rate", { rate: v });
    else showError("the request rate must be a number between 0 and 1");
  });
  change(swSel, "/api/sim/switching", "kind");
}

// The 3D view's host. A same-site iframe (same host, another port) shares this page's renderer
// process and main thread, so a software-rendered view starves our input ticks (measured in
// headless Chromium: rAF 6-8/s, 6 % of input frames past the dead-man). On loopback the other
// name for the same machine is another site, which gets its own process (rAF 60/s, age p50 4 ms).
// `?view_host=<host>` overrides it (e.g. `?view_host=127.0.0.1` on a page at 127.0.0.1: the plain rule).
const LOOPBACK_TWIN = { "127.0.0.1": "localhost", localhost: "127.0.0.1", "[::1]": "127.0.0.1" };
function viewHost() {
  const asked = new URLSearchParams(location.search).get("view_host");
  if (asked && /^[\w.\-:\[\]]+$/.test(asked)) return asked;
  return LOOPBACK_TWIN[location.hostname] || location.hostname;
}

function setupView(config) {
  if (config.view_path == null) {  // the server runs without its viewer
    $("view-off").hidden = false;
    $("view-link").hidden = true;
    return;
  }
  const url = new URL(config.view_path, location.href);  // this server's /view/, https when the page is
  if (config.view_twin) url.hostname = viewHost();  // sign-in off only: the cookie stays on this host
  const src = url.href;
  $("view").src = src;
  $("view-link").href = src;
}

// After a server restart viser's client does not reconnect by itself inside the iframe (it retries
// only while its own document has focus): load it again once our websocket is back.
function reloadView() {
  const view = $("view");
  if (view.getAttribute("src")) view.src = view.getAttribute("src");
}

// ---------------------------------------------------------------------------------------------
// Rendering.

const fmt = (v, digits = 1) => (typeof v === "number" && Number.isFinite(v) ? v.toFixed(digits) : "–");
function setText(id, text) {
  const el = $(id);
  if (el && el.textContent !== text) el.textContent = text;
}

let errorTimer = null;
function showError(text) {
  const el = $("hud-error");
  el.textContent = text;
  el.hidden = false;
  clearTimeout(errorTimer);
  errorTimer = setTimeout(() => { el.hidden = true; }, 6000);
}

function renderState(s) {
  setText("hud-mode", `${s.mode ?? "–"}${s.switching ? ` · switching: ${s.switching}` : ""}`);
  const ctl = $("hud-controller");
  const human = s.controller === "human";
  setText("hud-controller", s.waiting_for_person ? "MOVE A STICK TO START RECORDING"
    : human ? "YOU HAVE CONTROL" : s.controller === "agent" ? "AGENT FLYING" : "–");
  ctl.classList.toggle("human", human);
  ctl.classList.toggle("agent", s.controller === "agent");
  $("hud-paused").hidden = !s.paused;
  $("btn-pause").classList.toggle("active", Boolean(s.paused));
  $("btn-resume").classList.toggle("active", !s.paused);
  setText("hud-episode", `${s.episode ?? "–"}${s.episode_id != null ? ` (id ${s.episode_id})` : ""} · run ${s.run_id ?? "–"}`);
  setText("hud-step", String(s.step ?? "–"));
  const version = s.policy_version == null ? "no policy yet" : `v${s.policy_version}`;
  // the latency of a version is shown while it is new (30 s), not for as long as no newer one arrives
  const fresh = s.policy_age_s != null && s.policy_age_s <= 30;
  const latency = s.policy_latency_s == null || !fresh ? "" : ` · ${fmt(s.policy_latency_s)} s from data to flight`;
  // the observation history the version flies with (the run's k; a version of another k is refused)
  const k = s.policy_history ?? s.history;
  const hist = k == null ? "" : ` · history k=${k}`;
  const refused = s.policy_error ? ` · refused v${s.policy_rejected_version}: ${s.policy_error}` : "";
  setText("hud-policy", version + hist + latency + refused);
  $("hud-policy").classList.toggle("bad", Boolean(s.policy_error));
  renderSuccesses(s.recent_successes || []);
  setText("hud-outcome", s.last_outcome ?? "–");
  const w = s.worker || {};
  const off = w.enabled === false;  // the server was started without a training worker
  const doing = w.status ? w.status : "training";  // "idle", "training" (BC), "actor-critic: ..."
  setText("hud-worker", off ? "off" : `${w.alive ? doing : "down"} · ${w.restarts ?? 0} restarts`);
  $("hud-worker").classList.toggle("bad", !off && !w.alive);
  const seen = s.input_fresh ? `fresh (${s.input_source ?? "?"}, ${fmt(s.input_rate_hz, 0)} Hz)` : "none / stale";
  setText("hud-server-input", `${seen}${s.takeover ? " · take-over held" : ""}`);
  $("hud-server-input").classList.toggle("bad", !s.input_fresh);
  const p = s.position || [];
  setText("hud-position", `x ${fmt(p[0])} y ${fmt(p[1])} z ${fmt(p[2])} m · rtf ${fmt(s.rtf, 2)}`);
  syncSelect($("mode-select"), s.mode);
  syncSelect($("switching-select"), s.switching);
  drawPad(s.pad);
  renderWorkerProgress(w);
  renderEpisodeEnd(s);
  renderHelpRequest(s);
  renderInputStatus();
}

// Requested intervention: the agent asks the person to take over (a prompt over the view and a
// short beep when a request appears; the server keeps the prompt up for a few seconds).
let audio = null;
function beep() {
  try {
    audio = audio || new AudioContext();
    if (audio.state === "suspended") audio.resume();
    const osc = audio.createOscillator();
    const gain = audio.createGain();
    osc.frequency.value = 880;
    gain.gain.setValueAtTime(0.15, audio.currentTime);
    gain.gain.exponentialRampToValueAtTime(0.001, audio.currentTime + 0.25);
    osc.connect(gain).connect(audio.destination);
    osc.start();
    osc.stop(audio.currentTime + 0.25);
    T.beeps += 1;
  } catch (_) { /* no audio output: the prompt still shows */ }
}

function renderHelpRequest(s) {
  const requesting = s.mode === "requested-intervention";
  $("request-controls").hidden = !requesting;
  const rate = $("request-rate");
  if (s.request_rate != null && document.activeElement !== rate) rate.value = String(s.request_rate);
  const u = s.uncertainty == null ? "–" : s.uncertainty.toPrecision(2);
  setText("hud-requests", requesting ? `${s.requests ?? 0} this episode · uncertainty ${u}` : "–");
  const el = $("help-request");
  const show = requesting && Boolean(s.help_requested) && s.controller !== "human";
  if (show && el.hidden) {
    T.helpShown += 1;
    beep();
  }
  el.hidden = !show;
}

/** The worker's long work (pre-training, fitting the reward model): a bar, done / total, time left. */
function renderWorkerProgress(w) {
  renderProgress($("hud-progress"), $("hud-progress-bar"), $("hud-progress-text"), w.alive ? w.progress : null);
}

// The message at each episode's end: how it ended, how far from the pad, its return, who flew.
const END_SHOW_MS = 7000;
let endTimer = null;
function renderEpisodeEnd(s) {
  const e = s.last_episode;
  const key = e ? `${s.run_id}:${e.episode}` : null;
  if (key === T.endShown) return;
  const first = T.endShown === undefined;  // the page just opened: an old end is no news
  T.endShown = key;
  if (!e || first) return;
  const el = $("episode-end");
  el.textContent = endText(e, s.mode);
  el.className = `episode-end ${e.outcome}`;
  el.hidden = false;
  clearTimeout(endTimer);
  endTimer = setTimeout(() => { el.hidden = true; }, END_SHOW_MS);
}

function endText(e, mode) {
  const m = fmt(e.distance_m, 1);
  const head = {
    landed: `Landed on the pad (${m} m from its centre)`,
    missed: `Missed: touched down ${m} m from the pad's centre (a landing counts within 0.5 m)`,
    timeout: `Timeout: the episode ran out of time ${m} m from the pad's centre`,
    aborted: "Episode aborted (reset, mode change or new run)",
  }[e.outcome] || `Episode ended: ${e.outcome}`;
  const who = e.human_steps ? ` · you flew ${e.human_steps} of ${e.steps} steps` : ` · the agent flew all ${e.steps} steps`;
  const next = mode === "demonstration" ? " · next: move a stick to start the new one" : "";
  return `${head} · return ${fmt(e.return, 2)}${who}${next}`;
}

function syncSelect(sel, value) {
  if (value == null || document.activeElement === sel || sel.dataset.pending || sel.value === value) return;
  if (![...sel.options].some((o) => o.value === value)) sel.add(new Option(value, value));
  sel.value = value;
}

function renderSuccesses(list) {
  const box = $("hud-successes");
  const last = list.slice(-10);
  const key = last.map((b) => (b ? 1 : 0)).join("");
  if (box.dataset.key === key) return;
  box.dataset.key = key;
  const dots = [];
  for (let i = 0; i < 10 - last.length; i++) dots.push(dot("empty", "no episode"));
  last.forEach((ok) => dots.push(dot(ok ? "ok" : "fail", ok ? "success" : "failure")));
  box.replaceChildren(...dots);
  box.title = `${last.filter(Boolean).length}/${last.length} of the last episodes landed (oldest left)`;
}

function dot(cls, title) {
  const d = document.createElement("span");
  d.className = `dot ${cls}`;
  d.title = title;
  return d;
}

function renderLink() {
  const rtt = T.rttMs == null ? "" : ` · round trip ${fmt(T.rttMs, 0)} ms`;
  setText("hud-link", T.wsOpen ? `connected${rtt}` : "reconnecting…");
  $("hud-link").classList.toggle("bad", !T.wsOpen);
}

const KEY_HELP = "W/S throttle up/down, A/D yaw left/right, ↑/↓ pitch forward/back, ←/→ roll left/right, Space (held) take over";

function renderInputStatus() {
  if (T.readonly) return;  // the read-only note says it
  const mode = T.state && T.state.mode;
  const parts = [];
  const gp = lastPad;
  if (gp) {
    const mapping = gp.mapping === "standard" ? "" : " (non-standard mapping: the sticks may be wrong)";
    parts.push(`Gamepad: ${gp.id}${mapping} — left stick yaw/throttle, right stick roll/pitch`);
  } else {
    let extra = " (press a button on a gamepad to connect it)";
    if (!window.isSecureContext) extra = " (gamepads need https or localhost)";
    parts.push(`No gamepad — keyboard: ${KEY_HELP}${extra}`);
    if (!pageFocused) parts.push("keys released: click the page outside the 3D view to fly with the keyboard");
  }
  if (mode === "intervention") parts.push("hold the right trigger (or RB / Space) to take over");
  setText("input-status", parts.join(" · "));
  $("input-status").title = parts.join(" · ");  // one line on the page; the whole text on hover
  $("input-status").classList.toggle("warn", !gp && !pageFocused);
}

let liveKey = "";
function renderLive() {
  const i = lastInput;
  if (!i) return;
  const key = i.axes.join(",") + i.takeover;
  if (key === liveKey) return;
  liveKey = key;
  ["roll", "pitch", "yaw", "throttle"].forEach((name, k) => {
    const bar = $(`live-${name}`);
    const v = i.axes[k];
    bar.style.left = `${50 + Math.min(0, v) * 50}%`;
    bar.style.width = `${Math.abs(v) * 50}%`;
  });
  $("live-takeover").classList.toggle("on", i.takeover);
}

function drawPad(pad) {
  const c = $("pad-inset");
  const g = c.getContext("2d");
  const [px, py, r] = Array.isArray(pad) ? pad : [-1, -1, 0];
  g.fillStyle = "#10161c";
  g.fillRect(0, 0, c.width, c.height);
  g.strokeStyle = "#2c3a46";
  g.lineWidth = 2;
  g.beginPath();
  g.moveTo(c.width / 2, 0); g.lineTo(c.width / 2, c.height);
  g.moveTo(0, c.height / 2); g.lineTo(c.width, c.height / 2);
  g.stroke();
  if (!(px >= 0 && py >= 0 && r > 0)) {
    g.fillStyle = "#9aa7b2";
    g.font = "24px sans-serif";
    g.textAlign = "center";
    g.fillText("pad out of view", c.width / 2, c.height / 2 - 12);
    return;
  }
  g.beginPath();
  g.arc(px, py, r, 0, 2 * Math.PI);
  g.fillStyle = "rgba(255, 190, 60, 0.35)";
  g.fill();
  g.lineWidth = 3;
  g.strokeStyle = "#ffbe3c";
  g.stroke();
  g.beginPath();
  g.arc(px, py, 4, 0, 2 * Math.PI);
  g.fillStyle = "#ffbe3c";
  g.fill();
}

// ---------------------------------------------------------------------------------------------
// The first-run guide: shown until dismissed (remembered in localStorage), reopened by "help".

const GUIDE_KEY = "col.guide.dismissed";
function setupGuide() {
  let dismissed = false;
  try { dismissed = localStorage.getItem(GUIDE_KEY) === "1"; } catch (_) { /* storage off: show it */ }
  $("guide").hidden = dismissed;
  $("guide-close").addEventListener("click", (ev) => {
    ev.currentTarget.blur();
    $("guide").hidden = true;
    try { localStorage.setItem(GUIDE_KEY, "1"); } catch (_) { /* not remembered */ }
  });
  $("btn-help").addEventListener("click", (ev) => { ev.currentTarget.blur(); $("guide").hidden = !$("guide").hidden; });
}

// ---------------------------------------------------------------------------------------------
// The gamepad check: raw and dead-zoned axes, the mapped action, the latency of the input.

const padAges = [];
function notePadAge(ms) {
  padAges.push(ms);
  if (padAges.length > 60) padAges.shift();
}
const median = (xs) => { const v = [...xs].sort((a, b) => a - b); return v.length ? v[v.length >> 1] : null; };

function setupPadCheck() {
  $("pc-deadzone").textContent = DEADZONE.toFixed(2);
  $("pc-axes").replaceChildren(...[0, 1, 2, 3].map((i) => {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>axes[${i}]</td><td id="pc-raw-${i}">–</td><td class="bar"><div class="axis"><i><b id="pc-bar-${i}"></b></i></div></td>` +
      `<td id="pc-dz-${i}">–</td>`;
    return tr;
  }));
  $("btn-padcheck").addEventListener("click", (ev) => { ev.currentTarget.blur(); $("padcheck").hidden = !$("padcheck").hidden; });
  $("padcheck-close").addEventListener("click", (ev) => { ev.currentTarget.blur(); $("padcheck").hidden = true; });
}

function renderPadCheck() {
  const gp = activeGamepad();
  const status = $("pc-status");
  status.classList.toggle("wait", !gp);
  setText("pc-status", gp ? `${gp.id} · ${gp.mapping === "standard" ? "standard mapping" : "non-standard mapping: the sticks may be wrong"}`
    : window.isSecureContext ? "Press any button on the gamepad to connect it."
      : "Gamepads need https or localhost: press a button after opening the page there.");
  for (let i = 0; i < 4; i++) {
    const raw = gp && gp.axes.length > i ? gp.axes[i] : null;
    setText(`pc-raw-${i}`, raw == null ? "–" : raw.toFixed(3));
    setText(`pc-dz-${i}`, raw == null ? "–" : deadzone(raw).toFixed(3));
    const bar = $(`pc-bar-${i}`);
    const v = raw == null ? 0 : Math.max(-1, Math.min(1, raw));
    bar.style.left = `${50 + Math.min(0, v) * 50}%`;
    bar.style.width = `${Math.abs(v) * 50}%`;
  }
  const i = lastInput;
  const names = ["roll", "pitch", "yaw", "throttle"];
  setText("pc-action", !i ? "–" : `${names.map((n, k) => `${n} ${i.axes[k].toFixed(2)}`).join(" · ")} · take-over ${i.takeover ? "ON" : "off"} (${i.source})`);
  const age = median(padAges);
  const net = T.rttMs == null ? null : T.rttMs / 2;
  const parts = [gp && age != null ? `pad → page ${age.toFixed(0)} ms` : "pad → page –",
    net == null ? "page → server –" : `page → server ≈ ${net.toFixed(0)} ms (half the round trip)`];
  if (gp && age != null && net != null) parts.push(`total ≈ ${(age + net).toFixed(0)} ms`);
  setText("pc-latency", parts.join(" · "));
}

// ---------------------------------------------------------------------------------------------
// Roles: a labeler or viewer watches (read-only page: no flying, no controls, no websocket,
// which the server refuses them; the HUD is fed over HTTP).

function setReadonly(me) {
  T.readonly = true;
  document.body.classList.add("readonly");
  const note = $("readonly-note");
  note.textContent = `Read-only: you are signed in as ${me.name} (${me.role}); only a trainer flies and changes ` +
    "the sim. You can watch here, and label episodes on the label page.";
  note.hidden = false;
  setText("input-status", `watching as ${me.role}: the trainer flies`);
  setText("hud-link", "read-only (state over HTTP)");
}

async function watch() {
  try { setState(await api("GET", "/api/state")); } catch (_) { /* shown by the stale badge */ }
  $("hud-stale").hidden = performance.now() - lastStateAt < 2500;
}

// ---------------------------------------------------------------------------------------------

async function main() {
  drawPad(null);
  setupGuide();
  setupPadCheck();
  const me = (T.me = await whoAmI());
  showAccount(me);
  if (me && me.role !== "trainer") {
    setReadonly(me);
    const config = await loadConfig();
    T.config = config;
    setupView(config);
    $("hud-error").hidden = true;
    await watch();
    setInterval(watch, 1000);
    return;
  }
  renderInputStatus();
  renderLink();
  setupInput();
  startWorker();
  const config = await loadConfig();
  T.config = config;
  setupView(config);
  setupControls(config);
  $("hud-error").hidden = true;
  try { setState(await api("GET", "/api/state")); } catch (e) { showError(e.message); }
  setInterval(pollWhileClosed, 1000);
}

main();
