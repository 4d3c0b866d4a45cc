// The remote labeling page: a queue of recorded episodes, a 3D replay (three.js, vendored under
// vendor/three/) with play / pause / scrub, a timeline of who flew each step and of the labels so
// far, and good / bad labels of the whole episode or a range of its steps (docs/api.md, "Remote
// labeling"). The replay renders only when something changes or while playing: headless and
// GPU-less browsers render WebGL in software, where every frame costs the page's main thread.

import * as THREE from "three";
import { OrbitControls } from "/static/vendor/three/OrbitControls.js";
import { whoAmI, showAccount } from "./account.js";
import { api } from "./http.js";
import { setPreferencesActive } from "./preferences.js";
import { addVanAndPad, replayScene } from "./replay_scene.js";

const $ = (id) => document.getElementById(id);
const COLORS = { human: "#2fbf71", agent: "#3d8bfd", good: "#2fbf71", bad: "#e5534b", range: "#d4a72c" };
const QUEUE_LIMIT = 50;
const MODE_SHORT = { demonstration: "demo", intervention: "interv.", autonomous: "auto", evaluation: "eval" };
const QUEUE_REFRESH_MS = 10_000;
const RETRIES = 3;              // a label POST is retried this often (same client_id) on network errors
const DRONE_SCALE = 2.5;        // the 0.5 m drone drawn larger, so that it shows from 15 m away
const CAMERA_POSITION = [-11, -7, 9];  // as the trainer's view: behind the van (nose +x), above
const CAMERA_TARGET = [0, 0, 3.5];
const FRAME_MARGIN = 1.15;      // the framed flight fills 1/1.15 of the view

/** Test and debugging hook (docs/api.md). */
const L = (window.colLabel = {
  episodeId: null, range: [0, 0], step: 0, loaded: false, posted: 0, playing: false, frames: 0,
  webgl: null, error: null, me: null,
});

let replay = null;   // GET /api/episodes/{id}/replay of the loaded episode
let labels = [];     // its labels (GET /api/episodes/{id}/labels)
let queue = [];      // GET /api/label/queue
let loadToken = 0;   // the newest loadEpisode call; older answers are dropped
let posting = false;

// ---------------------------------------------------------------------------------------------
// HTTP.


let errorTimer = 0;
function showError(msg) {
  L.error = msg;
  $("error").textContent = msg;
  clearTimeout(errorTimer);
  errorTimer = setTimeout(() => { $("error").textContent = ""; }, 8000);
}

// ---------------------------------------------------------------------------------------------
// The 3D scene: ground, van, pad, drone, trail. Built once; a new episode only refills the trail.

const view = { renderer: null, scene: null, camera: null, controls: null, drone: null, trail: null,
               drop: null, staticBuilt: false, queued: false, userMoved: false };

function initScene() {
  const host = $("replay");
  try {
    view.renderer = new THREE.WebGLRenderer({ antialias: false, powerPreference: "low-power" });
  } catch (e) {
    L.webgl = false;
    $("replay-msg").textContent = `No 3D view: WebGL is not available here (${e.message}). The timeline still works.`;
    return;
  }
  L.webgl = true;
  const r = view.renderer;
  r.setPixelRatio(Math.min(1, window.devicePixelRatio || 1));  // software GL: never more pixels than CSS px
  host.prepend(r.domElement);
  const scene = (view.scene = replayScene());  // sky, lights, ground

  const cam = (view.camera = new THREE.PerspectiveCamera(50, 1, 0.1, 300));
  cam.up.set(0, 0, 1);  // MuJoCo's world: z up
  cam.position.set(...CAMERA_POSITION);
  view.controls = new OrbitControls(cam, r.domElement);
  view.controls.target.set(...CAMERA_TARGET);
  view.controls.update();
  view.controls.addEventListener("change", requestRender);
  view.controls.addEventListener("start", () => { view.userMoved = true; });

  const grid = new THREE.GridHelper(60, 30, 0x8aa080, 0x6f8566);
  grid.rotation.x = Math.PI / 2;  // GridHelper lies in x-z; the ground is x-y
  grid.position.z = 0.005;
  scene.add(grid);

  view.drone = makeDrone();
  scene.add(view.drone);
  view.drop = new THREE.Line(new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]),
                             new THREE.LineBasicMaterial({ color: 0x8b98a5 }));
  scene.add(view.drop);
  new ResizeObserver(resize).observe(host);
  resize();
}

function makeDrone() {
  const g = new THREE.Group();
  const dark = new THREE.MeshLambertMaterial({ color: 0x30343c });
  const body = new THREE.Mesh(new THREE.BoxGeometry(0.22, 0.1, 0.07), dark);
  g.add(body);
  for (const angle of [Math.PI / 4, -Math.PI / 4]) {  // the X of the arms
    const arm = new THREE.Mesh(new THREE.BoxGeometry(0.46, 0.035, 0.025), dark);
    arm.rotation.z = angle;
    g.add(arm);
  }
  const rotorMat = { front: new THREE.MeshLambertMaterial({ color: 0x3399e6 }),
                     back: new THREE.MeshLambertMaterial({ color: 0xd93333 }) };
  for (const [x, y] of [[0.16, 0.16], [0.16, -0.16], [-0.16, 0.16], [-0.16, -0.16]]) {
    const rotor = new THREE.Mesh(new THREE.CylinderGeometry(0.1, 0.1, 0.01, 12), x > 0 ? rotorMat.front : rotorMat.back);
    rotor.rotation.x = Math.PI / 2;  // cylinder axis y -> z
    rotor.position.set(x, y, 0.03);
    g.add(rotor);
  }
  g.scale.setScalar(DRONE_SCALE);
  return g;
}

function buildStatic(rep) {
  if (!view.scene || view.staticBuilt) return;
  addVanAndPad(view.scene, rep);
  view.staticBuilt = true;
}

function setTrail(rep) {
  if (!view.scene) return;
  if (view.trail) {
    view.scene.remove(view.trail);
    view.trail.geometry.dispose();
  }
  const n = rep.n_steps;
  const pts = new Float32Array(Math.max(1, n) * 3);
  rep.steps.pos.forEach((p, i) => pts.set(p, 3 * i));
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.BufferAttribute(pts, 3));
  geo.setDrawRange(0, 1);
  view.trail = new THREE.Line(geo, new THREE.LineBasicMaterial({ color: 0xffc828 }));
  view.trail.frustumCulled = false;
  view.scene.add(view.trail);
}

/** Point the camera (from the trainer view's direction) so that the whole flight and the van show;
 *  left alone once the person has orbited or zoomed. */
function frameFlight(rep) {
  if (!view.camera || view.userMoved) return;
  const box = new THREE.Box3();
  for (const p of rep.steps.pos) box.expandByPoint(new THREE.Vector3(...p));
  for (const v of rep.van) {
    const half = new THREE.Vector3(...v.size).multiplyScalar(0.5);
    const c = new THREE.Vector3(...v.pos);
    box.expandByPoint(c.clone().sub(half)).expandByPoint(c.clone().add(half));
  }
  const sphere = box.getBoundingSphere(new THREE.Sphere());
  const cam = view.camera;
  const vfov = THREE.MathUtils.degToRad(cam.fov);
  const hfov = 2 * Math.atan(Math.tan(vfov / 2) * cam.aspect);
  const dist = (FRAME_MARGIN * sphere.radius) / Math.sin(Math.min(vfov, hfov) / 2);
  const dir = new THREE.Vector3(...CAMERA_POSITION).sub(new THREE.Vector3(...CAMERA_TARGET)).normalize();
  cam.position.copy(sphere.center).addScaledVector(dir, dist);
  view.controls.target.copy(sphere.center);
  view.controls.update();
}

function poseScene(i) {
  if (!view.scene || !replay || !replay.n_steps) return;
  const [x, y, z] = replay.steps.pos[i];
  const [roll, pitch, yaw] = replay.steps.euler[i];
  view.drone.position.set(x, y, z);
  view.drone.rotation.set(roll, pitch, yaw, "ZYX");  // R = Rz(yaw) Ry(pitch) Rx(roll), the env's convention
  view.trail.geometry.setDrawRange(0, i + 1);
  const drop = view.drop.geometry.attributes.position;
  drop.setXYZ(0, x, y, z);
  drop.setXYZ(1, x, y, 0);
  drop.needsUpdate = true;
  view.drop.geometry.computeBoundingSphere();
}

function resize() {
  const host = $("replay");
  const w = Math.max(1, host.clientWidth), h = Math.max(1, host.clientHeight);
  if (view.renderer) {
    view.renderer.setSize(w, h);
    view.camera.aspect = w / h;
    view.camera.updateProjectionMatrix();
  }
  drawTimeline();
  requestRender();
}

/** One frame at the next animation frame (coalesced); while playing, frames keep coming. */
function requestRender() {
  if (view.queued) return;
  view.queued = true;
  requestAnimationFrame(frame);
}

function frame(now) {
  view.queued = false;
  if (play.on) advance(now);
  if (view.renderer) {
    view.renderer.render(view.scene, view.camera);
    L.frames++;
  }
  if (play.on) requestRender();
}

// ---------------------------------------------------------------------------------------------
// Playback: real speed (the episode's dt) times x1 / x2 / x4.

const play = { on: false, fromStep: 0, since: 0, speed: 1 };

function startPlaying() {
  if (!replay || !replay.n_steps) return;
  if (L.step >= replay.n_steps - 1) setStep(0);
  play.on = L.playing = true;
  play.fromStep = L.step;
  play.since = performance.now();
  $("btn-play").textContent = "❚❚ pause";
  requestRender();
}

function stopPlaying() {
  play.on = L.playing = false;
  $("btn-play").textContent = "▶ play";
}

function advance(now) {
  const steps = play.fromStep + ((now - play.since) / 1000 / replay.dt) * play.speed;
  const last = replay.n_steps - 1;
  setStep(Math.min(last, Math.floor(steps)), false);
  if (steps >= last) stopPlaying();
}

function setSpeed(v) {
  if (play.on) {  // keep the position: restart the clock from here
    play.fromStep = L.step;
    play.since = performance.now();
  }
  play.speed = v;
}

function setStep(i, render = true) {
  if (!replay || !replay.n_steps) return;
  i = Math.max(0, Math.min(replay.n_steps - 1, Math.round(i)));
  const changed = i !== L.step || render;
  L.step = i;
  if (!changed) return;
  poseScene(i);
  $("scrub").value = String(i);
  const s = replay.steps;
  const who = replay.controller_codes[s.controller[i]];
  $("step-readout").textContent =
    `step ${s.t[i]} / ${replay.n_steps - 1} · ${(i * replay.dt).toFixed(1)} s · z ${s.pos[i][2].toFixed(1)} m · ${who}`;
  drawTimeline();
  if (render) requestRender();
}

// ---------------------------------------------------------------------------------------------
// The timeline strip: who flew each step (top), the labels (lanes below), the selected range and
// the playhead. Click or drag: go to a step; shift-drag (or mark start / end): select a range.

const TL = { controllerH: 12, pad: 2 };

function drawTimeline() {
  const c = $("timeline");
  const w = Math.max(1, c.clientWidth);
  if (c.width !== w) c.width = w;
  const h = c.height;
  const g = c.getContext("2d");
  g.clearRect(0, 0, w, h);
  if (!replay || !replay.n_steps) return;
  const n = replay.n_steps;
  const x = (t) => (t / n) * w;
  // controller runs
  const ctl = replay.steps.controller;
  for (let a = 0; a < n;) {
    let b = a;
    while (b + 1 < n && ctl[b + 1] === ctl[a]) b++;
    g.fillStyle = replay.controller_codes[ctl[a]] === "human" ? COLORS.human : COLORS.agent;
    g.fillRect(x(a), 0, Math.max(1, x(b + 1) - x(a)), TL.controllerH);
    a = b + 1;
  }
  // labels, one lane each (squeezed when there are many)
  const top = TL.controllerH + TL.pad, avail = h - top - 1;
  const laneH = Math.max(3, Math.min(8, Math.floor(avail / Math.max(1, labels.length))));
  const lanes = Math.max(1, Math.floor(avail / laneH));  // more labels than lanes: they wrap around
  labels.forEach((lab, k) => {
    g.fillStyle = lab.label === "good" ? COLORS.good : COLORS.bad;
    g.globalAlpha = lab.label === "good" ? 0.75 : 0.9;
    g.fillRect(x(lab.t_start), top + (k % lanes) * laneH, Math.max(2, x(lab.t_end + 1) - x(lab.t_start)), laneH - 1);
  });
  g.globalAlpha = 1;
  // the selected range
  const [a, b] = L.range;
  g.fillStyle = COLORS.range;
  g.globalAlpha = 0.22;
  g.fillRect(x(a), 0, x(b + 1) - x(a), h);
  g.globalAlpha = 1;
  g.strokeStyle = COLORS.range;
  g.lineWidth = 1;
  g.strokeRect(x(a) + 0.5, 0.5, Math.max(1, x(b + 1) - x(a) - 1), h - 1);
  // the playhead
  g.fillStyle = "#ffffff";
  g.fillRect(Math.min(w - 2, x(L.step + 0.5) - 1), 0, 2, h);
}

function stepAt(ev) {
  const c = $("timeline");
  const r = c.getBoundingClientRect();
  return Math.floor(((ev.clientX - r.left) / Math.max(1, r.width)) * replay.n_steps);
}

function setupTimeline() {
  const c = $("timeline");
  let drag = null;  // {kind: "seek"} or {kind: "range", anchor}
  c.addEventListener("pointerdown", (ev) => {
    if (!replay || !replay.n_steps) return;
    c.setPointerCapture(ev.pointerId);
    const t = clampStep(stepAt(ev));
    if (ev.shiftKey) {
      drag = { kind: "range", anchor: t };
      setRange(t, t);
    } else {
      drag = { kind: "seek" };
      stopPlaying();
      setStep(t);
    }
  });
  c.addEventListener("pointermove", (ev) => {
    if (!drag || !replay) return;
    const t = clampStep(stepAt(ev));
    if (drag.kind === "range") setRange(Math.min(drag.anchor, t), Math.max(drag.anchor, t));
    else setStep(t);
  });
  const end = () => { drag = null; };
  c.addEventListener("pointerup", end);
  c.addEventListener("pointercancel", end);
}

const clampStep = (t) => Math.max(0, Math.min(replay.n_steps - 1, t));

// ---------------------------------------------------------------------------------------------
// The range and the labels.

function setRange(a, b) {
  L.range = [a, b];
  const n = replay ? replay.n_steps : 0;
  const dt = replay ? replay.dt : 0;
  const whole = n && a === 0 && b === n - 1;
  $("range-label").textContent = !n ? "–"
    : `steps ${a}–${b} (${(a * dt).toFixed(1)}–${((b + 1) * dt).toFixed(1)} s${whole ? ", whole episode" : ""})`;
  drawTimeline();
}

function markStart() {
  if (!replay) return;
  const [, b] = L.range;
  setRange(L.step, b < L.step ? replay.n_steps - 1 : b);
}

function markEnd() {
  if (!replay) return;
  const [a] = L.range;
  setRange(a > L.step ? 0 : a, L.step);
}

// A label is POSTed with an idempotency key: a retry after a lost answer is stored once.
const PAGE_ID = Math.random().toString(36).slice(2, 10);
let labelCount = 0;

async function sendLabel(label) {
  if (!replay || !L.loaded || posting) return;
  const episodeId = L.episodeId;
  const [t_start, t_end] = L.range;
  const body = { label, t_start, t_end, client_id: `r${PAGE_ID}-${++labelCount}` };
  posting = true;
  setLabelButtons();
  try {
    const res = await postWithRetries(`/api/episodes/${episodeId}/labels`, body);
    L.posted++;
    $("label-status").className = "ok";
    $("label-status").textContent =
      `${label} stored for episode ${episodeId}, steps ${t_start}–${t_end}${res.created ? "" : " (already stored)"}`;
    await refreshQueue();
    if ($("auto-next").checked) {
      const next = queue.find((q) => q.id !== episodeId);
      if (next) await loadEpisode(next.id);
      else await refreshLabels(episodeId);
    } else {
      await refreshLabels(episodeId);
    }
  } catch (e) {
    showError(e.message);
  } finally {
    posting = false;
    setLabelButtons();
  }
}

async function postWithRetries(path, body) {
  for (let attempt = 0; ; attempt++) {
    try {
      return await api("POST", path, body);
    } catch (e) {
      // retry what may not have reached the store: network errors and server errors, not refusals
      const retry = e.status === undefined || e.status >= 500;
      if (!retry || attempt >= RETRIES) throw e;
      await new Promise((r) => setTimeout(r, 300 * 2 ** attempt));
    }
  }
}

function setLabelButtons() {
  const off = !L.loaded || posting;
  for (const id of ["btn-good", "btn-bad"]) $(id).disabled = off;
}

async function refreshLabels(episodeId) {
  const got = await api("GET", `/api/episodes/${episodeId}/labels`);
  if (episodeId !== L.episodeId) return;
  labels = got.labels;
  renderAgreement(got.agreement);
  drawTimeline();
}

function renderAgreement(a) {
  const el = $("agreement");
  if (!a || a.agreement === null) {
    el.textContent = "no labels yet";
  } else {
    el.textContent = `${a.good} good · ${a.bad} bad — ${Math.round(100 * a.agreement)} % agree`;
  }
  const list = $("labels-list");
  list.replaceChildren(...labels.map((lab) => {
    const li = document.createElement("li");
    const b = document.createElement("b");
    b.className = lab.label;
    b.textContent = lab.label;
    li.append(b, ` steps ${lab.t_start}–${lab.t_end} · ${lab.user ?? "local"} · ${lab.source}`);
    return li;
  }));
}

// ---------------------------------------------------------------------------------------------
// The queue and loading an episode.

async function refreshQueue() {
  try {
    queue = await api("GET", `/api/label/queue?limit=${QUEUE_LIMIT}`);
  } catch (e) {
    showError(e.message);
    return;
  }
  renderQueue();
}

function renderQueue() {
  const tbody = $("queue").tBodies[0];
  tbody.replaceChildren(...queue.map((ep) => {
    const tr = document.createElement("tr");
    tr.dataset.id = ep.id;
    tr.className = [ep.success ? "ok" : "fail", ep.id === L.episodeId ? "current" : ""].join(" ");
    const cells = [
      [`#${ep.index} (id ${ep.id})`, "text"], [String(ep.run_id)], [ep.outcome ?? "–", "text outcome"],
      [MODE_SHORT[ep.mode] || ep.mode, "text"], [String(ep.n_steps)], [`${ep.good} / ${ep.bad}`],
      [ep.agreement === null ? "–" : `${Math.round(100 * ep.agreement)} %`],
    ];
    for (const [text, cls] of cells) {
      const td = document.createElement("td");
      td.textContent = text;
      if (cls) td.className = cls;
      tr.append(td);
    }
    tr.children[3].title = ep.mode;
    tr.addEventListener("click", () => loadEpisode(ep.id));
    return tr;
  }));
  $("queue-empty").hidden = queue.length > 0;
}

async function loadEpisode(id) {
  const token = ++loadToken;
  stopPlaying();
  L.loaded = false;
  setLabelButtons();
  $("replay-msg").hidden = false;
  $("replay-msg").textContent = `loading episode ${id}…`;
  let rep, labs;
  try {
    [rep, labs] = await Promise.all([api("GET", `/api/episodes/${id}/replay`), api("GET", `/api/episodes/${id}/labels`)]);
  } catch (e) {
    if (token === loadToken) {
      $("replay-msg").textContent = `could not load episode ${id}`;
      showError(e.message);
    }
    return;
  }
  if (token !== loadToken) return;  // another episode was picked meanwhile
  replay = rep;
  labels = labs.labels;
  L.episodeId = id;
  buildStatic(rep);
  setTrail(rep);
  frameFlight(rep);
  $("scrub").max = String(Math.max(0, rep.n_steps - 1));
  $("replay-msg").hidden = L.webgl !== false;
  L.step = -1;
  setRange(0, Math.max(0, rep.n_steps - 1));
  setStep(0);
  renderFacts(rep.episode);
  renderAgreement(labs.agreement);
  renderQueue();
  const url = new URL(location.href);
  url.searchParams.set("episode", id);
  history.replaceState(null, "", url);
  L.loaded = rep.n_steps > 0;
  setLabelButtons();
}

function renderFacts(ep) {
  const set = (id, v) => { $(id).textContent = v === null || v === undefined ? "–" : String(v); };
  set("f-episode", `#${ep.index} (id ${ep.id})`);
  set("f-run", ep.run_id);
  set("f-mode", ep.mode);
  set("f-outcome", ep.outcome + (ep.success === null ? "" : ep.success ? " (success)" : " (failure)"));
  set("f-return", ep.ret === null ? null : (+ep.ret).toPrecision(3));
  set("f-steps", ep.n_steps);
  set("f-human", ep.human_steps);
  set("f-interventions", ep.interventions);
  set("f-policy", ep.policy_version === null ? "none (before the first)" : `v${ep.policy_version}`);
  const tag = $("replay-tag");
  tag.hidden = false;
  tag.textContent = `episode #${ep.index} (id ${ep.id}) · run ${ep.run_id} · ${ep.mode} · ${ep.outcome}`;
}

// ---------------------------------------------------------------------------------------------
// Wiring.

function onKey(ev) {
  if (ev.ctrlKey || ev.metaKey || ev.altKey || !$("ab-layout").hidden) return;  // the A-or-B panel has its keys
  const tag = ev.target && ev.target.tagName;
  if (tag === "SELECT" || (tag === "INPUT" && ev.target.type !== "range" && ev.target.type !== "checkbox")) return;
  if (tag === "INPUT" && ev.target.type === "checkbox" && ev.code === "Space") return;  // it toggles the box
  const onScrub = ev.target === $("scrub");
  switch (ev.code) {
    case "KeyG": if (!ev.repeat) sendLabel("good"); break;
    case "KeyB": if (!ev.repeat) sendLabel("bad"); break;
    case "Space": ev.preventDefault(); if (!ev.repeat) (play.on ? stopPlaying() : startPlaying()); break;
    case "BracketLeft": markStart(); break;
    case "BracketRight": markEnd(); break;
    case "ArrowLeft": case "ArrowRight":
      if (onScrub) return;  // the range input steps by itself
      ev.preventDefault();
      stopPlaying();
      setStep(L.step + (ev.code === "ArrowLeft" ? -1 : 1) * (ev.shiftKey ? 10 : 1));
      break;
    default: return;
  }
}

async function showUser() {
  L.me = await whoAmI();
  showAccount(L.me);
}

/** The page's two tabs: good / bad labels of episodes, and "A or B?" between two clips. */
function setTab(ab) {
  $("tab-label").setAttribute("aria-pressed", String(!ab));
  $("tab-ab").setAttribute("aria-pressed", String(ab));
  $("label-layout").hidden = ab;
  if (ab) stopPlaying();
  setPreferencesActive(ab);
  if (!ab) resize();
  const url = new URL(location.href);
  if (ab) url.searchParams.set("mode", "ab"); else url.searchParams.delete("mode");
  history.replaceState(null, "", url);
}

async function start() {
  $("tab-label").addEventListener("click", (ev) => { ev.currentTarget.blur(); setTab(false); });
  $("tab-ab").addEventListener("click", (ev) => { ev.currentTarget.blur(); setTab(true); });
  // The tabs come disabled in the HTML: a click before this module ran (three.js is large, a busy
  // machine parses it for seconds) would be lost without a word.
  $("tab-label").disabled = $("tab-ab").disabled = false;
  if (new URL(location.href).searchParams.get("mode") === "ab") setTab(true);
  initScene();
  setupTimeline();
  $("btn-play").addEventListener("click", (ev) => { ev.currentTarget.blur(); play.on ? stopPlaying() : startPlaying(); });
  $("speed").addEventListener("change", (ev) => setSpeed(Number(ev.target.value)));
  $("scrub").addEventListener("input", (ev) => { stopPlaying(); setStep(Number(ev.target.value)); });
  $("btn-mark-start").addEventListener("click", (ev) => { ev.currentTarget.blur(); markStart(); });
  $("btn-mark-end").addEventListener("click", (ev) => { ev.currentTarget.blur(); markEnd(); });
  $("btn-whole").addEventListener("click", (ev) => { ev.currentTarget.blur(); if (replay) setRange(0, replay.n_steps - 1); });
  $("btn-good").addEventListener("click", (ev) => { ev.currentTarget.blur(); sendLabel("good"); });
  $("btn-bad").addEventListener("click", (ev) => { ev.currentTarget.blur(); sendLabel("bad"); });
  $("btn-refresh").addEventListener("click", (ev) => { ev.currentTarget.blur(); refreshQueue(); });
  window.addEventListener("keydown", onKey);
  setLabelButtons();
  showUser();
  await refreshQueue();
  const asked = Number(new URL(location.href).searchParams.get("episode"));
  if (asked > 0) await loadEpisode(asked);
  else if (queue.length) await loadEpisode(queue[0].id);
  else $("replay-msg").textContent = "nothing to label yet";
  setInterval(async () => {
    await refreshQueue();
    if (L.episodeId === null && !L.loaded && queue.length && loadToken === 0) await loadEpisode(queue[0].id);
  }, QUEUE_REFRESH_MS);
}

start();
