// The dashboard: a run's success vs human minutes (its main plot), training loss, episodes, human
// samples, interventions and policy versions, refreshed every 2 s (metrics fetched incrementally
// with ?after=). Plots: uPlot, vendored under vendor/uplot/ (a global `uPlot` from its IIFE build).
// Human time is the server's (GET /api/runs/{id}/human-time, col_core/learn/human_time.py's rules).

import { showAccount, whoAmI } from "./account.js";
import { renderProgress } from "./progress.js";

const $ = (id) => document.getElementById(id);
const uPlot = window.uPlot;
const REFRESH_MS = 2000;
const RUNS_EVERY = 5;          // refresh the run list every 5th round
const MAX_ROWS = 500;          // table rows shown (newest first)
const COLORS = { loss: "#3d8bfd", ret: "#d8e0e7", ok: "#2fbf71", fail: "#e5534b", rate: "#d4a72c", human: "#2fbf71", agent: "#3d8bfd" };

/** Seconds since the epoch from epoch seconds, epoch milliseconds or an ISO string. */
function toSec(v) {
  if (typeof v === "number") return v > 1e11 ? v / 1000 : v;
  if (typeof v === "string") {
    // Timestamps without a zone are the server's UTC.
    const iso = /[zZ]|[+-]\d\d:?\d\d$/.test(v) ? v : `${v}Z`;
    const t = Date.parse(iso);
    return Number.isFinite(t) ? t / 1000 : null;
  }
  return null;
}

async function getJSON(path) {
  const r = await fetch(path);
  if (!r.ok) throw new Error(`GET ${path}: ${r.status}`);
  return r.json();
}

// ---------------------------------------------------------------------------------------------
// State of the page.

let runId = null;           // the run shown
let followCurrent = true;   // follow the server's current run until the user picks one
let metricsAfter = 0;
let loss = { x: [], y: [] };
let latestMetric = {};
let round = 0;
const runHistories = new Map();  // run id -> its observation history k (the run's config; 0 before history)
const runHistory = (id) => runHistories.get(id);
const plots = {};           // element id -> uPlot
const dash = (window.colDashboard = { human: null, plots });  // the latest human-time answer and the plots (tests read them)

function resetRunData() {
  metricsAfter = 0;
  loss = { x: [], y: [] };
  latestMetric = {};
  for (const id of Object.keys(plots)) {
    plots[id].destroy();
    delete plots[id];
  }
  $("episodes-table").tBodies[0].replaceChildren();
  $("switches-table").tBodies[0].replaceChildren();
  $("human-table").tBodies[0].replaceChildren();
  $("human-summary").textContent = "";
  dash.human = null;
}

/** The run's stage changes (demonstration -> intervention -> evaluation -> RL), oldest first. */
function renderSwitches(switches) {
  const rows = switches.map((s) => {
    const tr = document.createElement("tr");
    tr.append(cell(clock(s.time)), cell(String(s.episode_index)), cell(s.from_mode), cell(s.to_mode), cell(s.reason));
    return tr;
  });
  $("switches-table").tBodies[0].replaceChildren(...rows);
}

// ---------------------------------------------------------------------------------------------
// Plots.

function plotWidth(el) {
  return Math.max(300, el.parentElement.clientWidth - 16);
}

/** Whole episode numbers on an x axis. */
const EPISODE_AXIS = { label: "episode", incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000] };
/** An episode x scale with half an episode of room each side (bars, single points). */
// (From the data itself: uPlot widens a single point's range to 0..100 before calling this.)
const EPISODE_X = {
  time: false,
  range: (u, min, max) => {
    const xs = u.data[0];
    return xs.length ? [xs[0] - 0.5, xs[xs.length - 1] + 0.5] : [min, max];
  },
};
/** A count axis from 0 (0..1 when everything is 0, instead of uPlot's 0..100). */
const COUNT_Y = { range: (u, min, max) => [0, Math.max(1, max * 1.1)] };
/** Tick labels with 3 significant digits (sparse returns are tiny; uPlot would print 0, 0, 0). */
const tickValues = (u, splits) => splits.map((v) => (v == null ? "" : String(+v.toPrecision(3))));
const axis = (extra = {}) => ({ stroke: "#8b98a5", grid: { stroke: "#2a3540", width: 1 }, ticks: { stroke: "#2a3540" }, ...extra });

/** Draw `data` into the plot `id`, creating it (with `opts()`) the first time there is data. */
function show(id, opts, data) {
  const el = $(id);
  if (!data[0].length) {
    if (!plots[id]) el.replaceChildren(Object.assign(document.createElement("div"), { className: "empty", textContent: "no data yet" }));
    return;
  }
  if (!plots[id]) {
    el.replaceChildren();
    plots[id] = new uPlot({ width: plotWidth(el), height: 220, ...opts() }, data, el);
    return;
  }
  plots[id].setData(data);
}

const bars = uPlot.paths && uPlot.paths.bars ? uPlot.paths.bars({ size: [0.6, 40] }) : undefined;
const stepped = uPlot.paths && uPlot.paths.stepped ? uPlot.paths.stepped({ align: 1 }) : undefined;

/** Minutes from 0 (0..1 with no time spent yet). */
const MINUTES_X = { time: false, range: (u, min, max) => [0, Math.max(max * 1.05, 1 / 60)] };

const PLOT_OPTS = {
  "plot-human": () => ({
    scales: { x: MINUTES_X, y: { range: [0, 1.05] } },
    axes: [axis({ label: "human minutes", values: tickValues }), axis({ label: "success" })],
    series: [
      { label: "human minutes" },
      { label: "success rate (last 10 agent episodes)", stroke: COLORS.ok, width: 2, points: { show: true, size: 6, fill: COLORS.ok } },
    ],
  }),
  "plot-loss": () => ({
    // Wall-clock times read as dates; anything else (seconds into the run) as plain numbers.
    scales: { x: { time: loss.x[0] > 1e8 }, y: { distr: 3 } },
    axes: [axis(), axis({ label: "loss_bc" })],
    series: [{}, { label: "loss_bc", stroke: COLORS.loss, width: 1.5, spanGaps: true }],
  }),
  "plot-return": () => ({
    scales: { x: EPISODE_X, y: {}, rate: { range: [0, 1.05] } },
    axes: [axis(EPISODE_AXIS), axis({ label: "return", values: tickValues, size: 64 }),
      axis({ scale: "rate", side: 1, label: "success", grid: { show: false } })],
    series: [
      { label: "episode" },
      { label: "return", stroke: COLORS.ret, width: 1, points: { show: true, size: 5 } },
      { label: "success", scale: "rate", stroke: COLORS.ok, width: 0, points: { show: true, size: 6, fill: COLORS.ok } },
      { label: "success rate (last 10)", scale: "rate", stroke: COLORS.rate, width: 2 },
    ],
  }),
  "plot-samples": () => ({
    scales: { x: EPISODE_X, y: COUNT_Y },
    axes: [axis(EPISODE_AXIS), axis({ label: "human samples" })],
    series: [{ label: "episode" }, { label: "cumulative human samples", stroke: COLORS.human, width: 2, fill: "rgba(47,191,113,0.12)" }],
  }),
  "plot-interventions": () => ({
    scales: { x: EPISODE_X, y: COUNT_Y },
    axes: [axis(EPISODE_AXIS), axis({ label: "interventions" })],
    series: [{ label: "episode" }, { label: "interventions", stroke: COLORS.rate, fill: "rgba(212,167,44,0.5)", paths: bars, points: { show: !bars } }],
  }),
  "plot-versions": () => ({
    scales: { x: { time: true }, samples: {} },
    axes: [axis(), axis({ label: "version" }), axis({ scale: "samples", side: 1, label: "samples", grid: { show: false } })],
    series: [
      { label: "time" },
      { label: "policy version", stroke: COLORS.agent, width: 2, paths: stepped, points: { show: true, size: 5 } },
      { label: "samples learned from", scale: "samples", stroke: COLORS.human, width: 1, dash: [4, 4] },
    ],
  }),
};

function renderEpisodes(episodes) {
  const eps = [...episodes].sort((a, b) => a.index - b.index);
  const x = eps.map((e) => e.index);
  const ret = eps.map((e) => (typeof e.ret === "number" ? e.ret : null));
  const success = eps.map((e) => (e.success == null ? null : e.success ? 1 : 0));
  const rate = success.map((_, i) => {
    const window = success.slice(Math.max(0, i - 9), i + 1).filter((v) => v !== null);
    return window.length ? window.reduce((a, b) => a + b, 0) / window.length : null;
  });
  let total = 0;
  const cumHuman = eps.map((e) => (total += e.human_steps || 0));
  show("plot-return", PLOT_OPTS["plot-return"], [x, ret, success, rate]);
  show("plot-samples", PLOT_OPTS["plot-samples"], [x, cumHuman]);
  show("plot-interventions", PLOT_OPTS["plot-interventions"], [x, eps.map((e) => e.interventions ?? null)]);
  renderTable(eps);
  return { n: eps.length, human: total, successes: success.filter((v) => v === 1).length };
}

const minutes = (sec) => fmt(sec / 60, 1);

/** The main plot and the human-time table: what the run cost the person, and what it bought. */
function renderHumanTime(h) {
  dash.human = h;
  show("plot-human", PLOT_OPTS["plot-human"], [h.curve.map((p) => p.minutes), h.curve.map((p) => p.success)]);
  const to = Object.entries(h.thresholds)
    .map(([k, v]) => `${Math.round(100 * Number(k))} %: ${v == null ? "not reached" : `${fmt(v, 1)} min`}`);
  const t = h.total;
  $("human-summary").textContent = `human time ${minutes(t.total_s)} min (flying ${minutes(t.flying_s)}, ` +
    `watching ${minutes(t.watching_s)}, labeling ${minutes(t.labeling_s)}) · minutes to success ${to.join(", ")}`;
  const rows = [...h.stages, { mode: "total", episodes: h.stages.reduce((a, s) => a + s.episodes, 0), ...t }]
    .map((s) => {
      const tr = document.createElement("tr");
      tr.append(cell(s.mode, "text"), cell(String(s.episodes)), cell(minutes(s.flying_s)), cell(minutes(s.watching_s)),
        cell(minutes(s.labeling_s)), cell(minutes(s.total_s)));
      return tr;
    });
  $("human-table").tBodies[0].replaceChildren(...rows);
  return t.total_s;
}

function renderCheckpoints(checkpoints) {
  const cps = checkpoints
    .map((c) => ({ t: toSec(c.created_at), version: c.version, n: c.n_samples }))
    .filter((c) => c.t !== null)
    .sort((a, b) => a.t - b.t);
  show("plot-versions", PLOT_OPTS["plot-versions"], [cps.map((c) => c.t), cps.map((c) => c.version), cps.map((c) => c.n ?? null)]);
  return cps.length ? cps[cps.length - 1].version : null;
}

function addMetrics(rows) {
  for (const m of rows) {
    if (typeof m.id === "number" && m.id > metricsAfter) metricsAfter = m.id;
    latestMetric[m.name] = m.value;
    if (m.name !== "loss_bc") continue;
    const t = toSec(m.time);
    if (t === null) continue;
    loss.x.push(t);
    loss.y.push(typeof m.value === "number" && m.value > 0 ? m.value : null);  // log scale: > 0 only
  }
  show("plot-loss", PLOT_OPTS["plot-loss"], [loss.x, loss.y]);
}

// ---------------------------------------------------------------------------------------------
// The table.

const fmt = (v, d = 2) => (typeof v === "number" && Number.isFinite(v) ? v.toFixed(d) : "–");
function cell(text, cls) {
  const td = document.createElement("td");
  td.textContent = text ?? "–";
  if (cls) td.className = cls;
  return td;
}
function clock(v) {
  const t = toSec(v);
  return t === null ? "–" : new Date(t * 1000).toLocaleTimeString();
}
function duration(a, b) {
  const t0 = toSec(a);
  const t1 = toSec(b);
  return t0 === null || t1 === null ? "running" : `${(t1 - t0).toFixed(1)} s`;
}

let tableKey = "";
function renderTable(eps) {
  const newest = eps.slice(-MAX_ROWS).reverse();
  const key = newest.map((e) => `${e.id}:${e.outcome}:${e.n_steps}:${e.label}`).join("|");
  if (key === tableKey) return;
  tableKey = key;
  const rows = newest.map((e) => {
    const tr = document.createElement("tr");
    if (e.success === true) tr.className = "ok";
    else if (e.success === false) tr.className = "fail";
    tr.append(
      cell(String(e.index)), cell(e.mode, "text"), cell(String(e.seed ?? "–")),
      cell(e.policy_version == null ? "–" : `v${e.policy_version}`), cell(clock(e.started_at)),
      cell(duration(e.started_at, e.ended_at)), cell(e.outcome ?? "…", "text outcome"),
      cell(e.success == null ? "–" : e.success ? "yes" : "no"), cell(fmt(e.ret)),
      cell(String(e.n_steps ?? "–")), cell(String(e.human_steps ?? "–")),
      cell(String(e.interventions ?? "–")),
      // steps the agent flew while the person's input was stalled: a demonstration with agent steps
      cell(e.stalled_steps ? String(e.stalled_steps) : "", e.stalled_steps ? "stalled" : ""),
      // the episode's own label, else its labels' counts (live presses and replay labels)
      cell(e.label ?? (e.good || e.bad ? `${e.good} good / ${e.bad} bad` : ""), "text"),
    );
    return tr;
  });
  $("episodes-table").tBodies[0].replaceChildren(...rows);
}

// ---------------------------------------------------------------------------------------------
// Runs and the refresh loop.

async function loadRuns(currentId) {
  const runs = await getJSON("/api/runs");
  runs.sort((a, b) => (toSec(b.created_at) ?? 0) - (toSec(a.created_at) ?? 0) || b.id - a.id);
  for (const r of runs) runHistories.set(r.id, (r.config && r.config.history) ?? 0);
  const sel = $("run-select");
  const key = runs.map((r) => `${r.id}:${r.status}:${r.episodes}`).join("|");
  if (sel.dataset.key !== key) {
    sel.dataset.key = key;
    sel.replaceChildren(...runs.map((r) => {
      const current = r.id === currentId ? " (current)" : "";
      return new Option(`#${r.id} ${r.name ?? ""}${current} · ${r.episodes ?? 0} episodes · ${r.status ?? ""}`, String(r.id));
    }));
  }
  return runs;
}

function selectRun(id) {
  if (id === runId) return;
  runId = id;
  resetRunData();
  tableKey = "";
  $("run-select").value = id == null ? "" : String(id);
  $("export-csv").href = id == null ? "#" : `/api/runs/${id}/export.csv`;
  const url = new URL(location.href);
  if (id == null) url.searchParams.delete("run");
  else url.searchParams.set("run", String(id));
  history.replaceState(null, "", url);
}

async function currentRunId() {
  try {
    const s = await getJSON("/api/state");
    return s && s.run_id != null ? s.run_id : null;
  } catch (_) {
    return null;
  }
}

/** The training worker as the sim's state reports it: alive, restarts, phase, updates/s, progress. */
async function refreshWorker() {
  const w = (await getJSON("/api/state")).worker || {};
  const el = $("dash-worker");
  if (w.enabled === false) {
    el.textContent = "worker: off (the server runs without one)";
  } else {
    const rate = w.updates_per_s == null ? "" : ` · ${fmt(w.updates_per_s, 0)} updates/s`;
    el.textContent = `worker: ${w.alive ? "alive" : "down"} · ${w.restarts ?? 0} restarts · ` +
      `${w.status ?? "starting"}${rate}`;
  }
  el.classList.toggle("bad", w.enabled !== false && !w.alive);
  renderProgress($("dash-progress"), $("dash-progress-bar"), $("dash-progress-text"), w.alive ? w.progress : null);
}

async function refresh() {
  await refreshWorker();
  if (round % RUNS_EVERY === 0 || runId === null) {
    const current = await currentRunId();
    const runs = await loadRuns(current);
    if (followCurrent) selectRun(current ?? (runs.length ? runs[0].id : null));
    if (runId !== null) $("run-select").value = String(runId);
  }
  round += 1;
  if (runId === null) return;
  const id = runId;
  const [metrics, episodes, checkpoints, switches, human] = await Promise.all([
    getJSON(`/api/runs/${id}/metrics?after=${metricsAfter}`),
    getJSON(`/api/runs/${id}/episodes`),
    getJSON(`/api/runs/${id}/checkpoints`),
    getJSON(`/api/runs/${id}/switches`),
    // its own failure (say a mode without a human-time rule) leaves the rest of the page working
    getJSON(`/api/runs/${id}/human-time`).catch(() => null),
  ]);
  if (id !== runId) return;  // the user switched runs meanwhile
  addMetrics(metrics);
  renderSwitches(switches);
  const ep = renderEpisodes(episodes);
  const version = renderCheckpoints(checkpoints);
  const humanS = human ? renderHumanTime(human) : null;
  const m = latestMetric;
  $("summary").textContent = [
    `${ep.n} episodes`, `${ep.successes} landed`, humanS == null ? null : `${minutes(humanS)} human min`,
    `${ep.human} human samples`,
    `policy ${version == null ? "none" : `v${version}`}`,
    `history k=${runHistory(id) ?? "?"}`,
    // version selection (evaluation / RL): the version the run keeps, and its record
    m.champion_version != null
      ? `kept v${m.champion_version} (return ${fmt(m.champion_score)} over ${m.champion_episodes ?? "?"} episodes; ` +
        `${m.selection_kept ?? 0} kept, ${m.selection_rejected ?? 0} rejected)`
      : null,
    m.updates != null ? `${m.updates} updates` : null,
    m.train_seconds != null ? `${fmt(m.train_seconds, 0)} s training` : null,
  ].filter(Boolean).join(" · ");
}

let timer = null;
let busy = false;
let again = false;

/** One refresh now, then every REFRESH_MS; a call during a refresh runs another right after. */
async function loop() {
  clearTimeout(timer);
  timer = null;
  if (busy) { again = true; return; }
  busy = true;
  try {
    await refresh();
    $("dash-status").textContent = `updated ${new Date().toLocaleTimeString()}`;
  } catch (e) {
    $("dash-status").textContent = `server unreachable (${e.message})`;
  }
  busy = false;
  if (again) { again = false; loop(); return; }
  timer = setTimeout(loop, REFRESH_MS);
}

function main() {
  whoAmI().then(showAccount);
  const fromUrl = Number(new URL(location.href).searchParams.get("run"));
  if (Number.isInteger(fromUrl) && fromUrl > 0) {
    followCurrent = false;
    selectRun(fromUrl);
  }
  $("run-select").addEventListener("change", (ev) => {
    followCurrent = false;
    selectRun(Number(ev.target.value));
    loop();
  });
  new ResizeObserver(() => {
    for (const [id, p] of Object.entries(plots)) p.setSize({ width: plotWidth($(id)), height: 220 });
  }).observe(document.querySelector(".content"));
  loop();
}

main();
