// The "A or B?" panel of the labeling page: two clips of recorded episodes side by side, each in
// its own small 3D view (three.js, vendored, the same scene as the page's replay: ground, van,
// pad, drone and its trail), looping together; the labeler answers A, B, same or skip
// (buttons or keys A / B / S / X). The pair comes from GET /api/preferences/next (the reward
// model's most uncertain pair), the clips' flights from the replay route, the answer goes to
// POST /api/preferences with an idempotency key (docs/api.md, "Preference labels").

import * as THREE from "three";
import { api } from "./http.js";
import { addVanAndPad, replayScene } from "./replay_scene.js";

const $ = (id) => document.getElementById(id);
const KEYS = { KeyA: "a", KeyB: "b", KeyS: "same", KeyX: "skip" };
const RETRIES = 3;
const DRONE_SCALE = 2.5;
const CAMERA_DIR = [-11, -7, 9];  // the replay's: behind the van, above
const REPLAY_CACHE = 8;
const PAUSE_STEPS = 6;
const ASK_AGAIN_MS = 3000;      // a new request for a pair after none or a failed one            // a loop holds the last frame this many steps before it restarts

/** Test and debugging hook (docs/api.md). */
const P = (window.colPrefs = { active: false, pair: null, loaded: false, posted: 0, frames: 0, step: 0,
                               webgl: null, error: null, last: null });

const replays = new Map();  // episode id -> replay JSON (the newest few)
const views = {};
let posting = false, timer = 0, token = 0;
const PAGE_ID = Math.random().toString(36).slice(2, 10);
let answerCount = 0;

async function replayOf(id) {
  if (replays.has(id)) return replays.get(id);
  const rep = await api("GET", `/api/episodes/${id}/replay`);
  replays.set(id, rep);
  while (replays.size > REPLAY_CACHE) replays.delete(replays.keys().next().value);
  return rep;
}

// ---------------------------------------------------------------------------------------------
// One clip's view.

class ClipView {
  constructor(host) {
    this.host = host;
    this.msg = host.querySelector(".replay-msg");
    this.rep = null;
    this.range = [0, 0];
    try {
      this.renderer = new THREE.WebGLRenderer({ antialias: false, powerPreference: "low-power" });
    } catch (e) {
      this.renderer = null;
      P.webgl = false;
      this.msg.textContent = `No 3D view: WebGL is not available here (${e.message}).`;
      return;
    }
    P.webgl = true;
    this.renderer.setPixelRatio(Math.min(1, window.devicePixelRatio || 1));
    host.prepend(this.renderer.domElement);
    const scene = (this.scene = replayScene());
    this.camera = new THREE.PerspectiveCamera(50, 1, 0.1, 300);
    this.camera.up.set(0, 0, 1);
    this.drone = new THREE.Mesh(new THREE.BoxGeometry(0.46, 0.46, 0.08), new THREE.MeshLambertMaterial({ color: 0x30343c }));
    this.drone.scale.setScalar(DRONE_SCALE);
    scene.add(this.drone);
    this.built = false;
    new ResizeObserver(() => this.resize()).observe(host);
  }

  buildStatic(rep) {
    if (!this.scene || this.built) return;
    addVanAndPad(this.scene, rep);
    this.built = true;
  }

  load(rep, t0, t1) {
    this.rep = rep;
    this.range = [t0, t1];
    if (!this.scene) return;
    this.buildStatic(rep);
    if (this.trail) { this.scene.remove(this.trail); this.trail.geometry.dispose(); }
    const pos = rep.steps.pos.slice(t0, t1 + 1);
    const pts = new Float32Array(Math.max(1, pos.length) * 3);
    pos.forEach((p, i) => pts.set(p, 3 * i));
    const geo = new THREE.BufferGeometry();
    geo.setAttribute("position", new THREE.BufferAttribute(pts, 3));
    this.trail = new THREE.Line(geo, new THREE.LineBasicMaterial({ color: 0xffc828 }));
    this.trail.frustumCulled = false;
    this.scene.add(this.trail);
    this.frame(pos, rep);
    this.msg.hidden = true;
    this.resize();
  }

  /** The camera from the replay's direction, framing the clip and the pad. */
  frame(pos, rep) {
    const box = new THREE.Box3();
    for (const p of pos) box.expandByPoint(new THREE.Vector3(...p));
    box.expandByPoint(new THREE.Vector3(...rep.pad.centre));
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    const r = Math.max(2.5, sphere.radius);
    const dir = new THREE.Vector3(...CAMERA_DIR).normalize();
    this.camera.position.copy(sphere.center).addScaledVector(dir, 1.3 * r / Math.sin(THREE.MathUtils.degToRad(25)));
    this.camera.lookAt(sphere.center);
  }

  setStep(k) {
    if (!this.rep) return;
    const [t0, t1] = this.range;
    const i = Math.min(t1, t0 + k);
    const [x, y, z] = this.rep.steps.pos[i];
    const [roll, pitch, yaw] = this.rep.steps.euler[i];
    if (this.scene) {
      this.drone.position.set(x, y, z);
      this.drone.rotation.set(roll, pitch, yaw, "ZYX");
      this.trail.geometry.setDrawRange(0, i - t0 + 1);
      this.renderer.render(this.scene, this.camera);
      P.frames++;
    }
  }

  resize() {
    if (!this.renderer) return;
    const w = Math.max(1, this.host.clientWidth), h = Math.max(1, this.host.clientHeight);
    this.renderer.setSize(w, h);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    if (this.rep) this.setStep(P.step);
  }
}

// ---------------------------------------------------------------------------------------------
// The pair: fetch, show, loop, answer.

function showError(msg) {
  P.error = msg;
  $("pref-error").textContent = msg;
}

function setButtons() {
  for (const id of ["btn-pref-a", "btn-pref-b", "btn-pref-same", "btn-pref-skip"]) $(id).disabled = !P.loaded || posting;
}

function caption(id, clip, rep) {
  const ep = rep.episode, dt = rep.dt;
  $(id).textContent = `episode #${ep.index} (id ${ep.id}) · ${ep.mode} · steps ${clip.t_start}–${clip.t_end} ` +
    `(${(clip.t_start * dt).toFixed(1)}–${((clip.t_end + 1) * dt).toFixed(1)} s)`;
}

async function nextPair() {
  const mine = ++token;
  P.loaded = false;
  setButtons();
  clearInterval(timer);
  // Ask again in a few seconds: as episodes end (no pair yet), or after a failed request (a busy
  // or restarting server must not leave the panel dead until the page is reloaded).
  const again = () => setTimeout(() => { if (mine === token && P.active) nextPair(); }, ASK_AGAIN_MS);
  let pair;
  try {
    pair = await api("GET", "/api/preferences/next");
  } catch (e) {
    showError(`${e.message} (asking again)`);
    if (mine === token) again();
    return;
  }
  if (mine !== token) return;
  P.pair = pair;
  if (!pair.a) {
    $("pref-status").textContent = "No pair to compare yet: pairs come from the run's ended episodes.";
    for (const v of Object.values(views)) { v.msg.hidden = false; v.msg.textContent = "–"; }
    again();
    return;
  }
  let ra, rb;
  try {
    [ra, rb] = await Promise.all([replayOf(pair.a.episode_id), replayOf(pair.b.episode_id)]);
  } catch (e) {
    showError(`${e.message} (asking again)`);
    if (mine === token) again();
    return;
  }
  if (mine !== token) return;
  if (P.error) showError("");
  views.a.load(ra, pair.a.t_start, pair.a.t_end);
  views.b.load(rb, pair.b.t_start, pair.b.t_end);
  caption("cap-a", pair.a, ra);
  caption("cap-b", pair.b, rb);
  $("pref-why").textContent = pair.scored_by === null ? "order: random (no reward model yet)"
    : `chosen by R_H of v${pair.scored_by}: uncertainty ${pair.uncertainty.toFixed(2)}`;
  P.loaded = true;
  setButtons();
  loop(Math.max(pair.a.t_end - pair.a.t_start, pair.b.t_end - pair.b.t_start) + 1, ra.dt);
}

function loop(steps, dt) {
  P.step = 0;
  views.a.setStep(0);
  views.b.setStep(0);
  timer = setInterval(() => {
    P.step = (P.step + 1) % (steps + PAUSE_STEPS);
    const k = Math.min(P.step, steps - 1);
    views.a.setStep(k);
    views.b.setStep(k);
  }, 1000 * dt);
}

async function answer(value) {
  if (!P.loaded || posting || !P.active) return;
  const { a, b } = P.pair;
  const body = { a, b, answer: value, client_id: `p${PAGE_ID}-${++answerCount}` };
  posting = true;
  setButtons();
  try {
    const res = await postWithRetries("/api/preferences", body);
    P.posted++;
    P.last = { ...body, id: res.id };
    $("pref-status").className = "ok";
    $("pref-status").textContent = `"${value}" stored (answer ${res.id})${res.created ? "" : " (already stored)"}`;
    posting = false;
    await nextPair();
  } catch (e) {
    showError(e.message);
  } finally {
    posting = false;
    setButtons();
  }
}

async function postWithRetries(path, body) {
  for (let attempt = 0; ; attempt++) {
    try {
      return await api("POST", path, body);
    } catch (e) {
      const retry = e.status === undefined || e.status >= 500;  // lost, not refused: the same key again
      if (!retry || attempt >= RETRIES) throw e;
      await new Promise((r) => setTimeout(r, 300 * 2 ** attempt));
    }
  }
}

function onKey(ev) {
  if (!P.active || ev.ctrlKey || ev.metaKey || ev.altKey || ev.repeat) return;
  const tag = ev.target && ev.target.tagName;
  if (tag === "INPUT" || tag === "SELECT" || tag === "TEXTAREA") return;
  const value = KEYS[ev.code];
  if (!value) return;
  ev.preventDefault();
  answer(value);
}

/** Show or hide the panel (the page's tabs); the first show builds the views. */
export function setPreferencesActive(on) {
  P.active = on;
  $("ab-layout").hidden = !on;
  if (!on) { clearInterval(timer); return; }
  if (!views.a) {
    views.a = new ClipView($("view-a"));
    views.b = new ClipView($("view-b"));
    for (const [id, v] of [["btn-pref-a", "a"], ["btn-pref-b", "b"], ["btn-pref-same", "same"], ["btn-pref-skip", "skip"]]) {
      $(id).addEventListener("click", (ev) => { ev.currentTarget.blur(); answer(v); });
    }
    window.addEventListener("keydown", onKey);
  }
  nextPair();
}
