"""`col bench cycle-live`: one whole Cycle-of-Learning through a real server, flown by simulated people.

For each simulated participant a real ``col serve`` runs (its sim loop, store, and supervised
worker process; no 3D view), with the budget switching function moving the run through
demonstration -> intervention -> evaluation -> RL on its own. A websocket client plays the
people: it subscribes to the per-step stream (``{"type": "subscribe"}``: every state someone is
about to act on, with the agent's proposal) and answers each state as the person would:

- demonstration: the simulated human flies (``SimulatedHuman.act``);
- intervention: the simulated human watches the agent's proposal and takes over when it goes
  wrong (``supervise``; input with ``takeover``);
- evaluation: the simulated evaluator presses good / bad over the websocket (``label``
  messages, credited by the server over its window), and labels the final approach (the last
  2 s) of each episode from its outcome through the labeling route, as a remote labeler would;
- RL: nobody; the agent flies and learns from R_H.

At the end of each stage the client pauses the sim, waits until the worker has learned from
every step of the stage (BC: a final version over all human samples; actor-critic: the worker
idle after the stage's last episode), and keeps a copy of that policy. After the run, each
copy is evaluated on the same 100 seeded landings as the offline cycle (``EVAL_SEED``).
The sim runs at ``--pace`` times real time so that a cycle takes minutes; the loop's jitter and
overruns are reported from ``/api/stats``.
"""

from __future__ import annotations

import json
import math
import queue
import shlex
import shutil
import sys
import tempfile
import threading
import time
import urllib.error
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np

from app.worker.status import Heartbeat, WorkerStatus
from col_core.bench import human_time
from col_core.bench.runner import mean_se
from col_core.cli import Opt, every, flat, parse
from col_core.cycle.modality import FULL_PROGRESSION
from col_core.envs.quadrotor.landing import CONTROL_HZ
from col_core.learn.history import DEFAULT_HISTORY

STAGES = tuple(m.value for m in FULL_PROGRESSION)


@dataclass(frozen=True)
class LiveCycleConfig:
    """One live cycle per participant: the stages' sizes (the server's budget switching) and the server's settings."""

    demo_episodes: int = 2
    """Stage 1: episodes the simulated human demonstrates."""
    intervention_episodes: int = 2
    """Stage 2: episodes the agent flies with the simulated human ready to take over."""
    evaluation_episodes: int = 10
    """Stage 3: episodes the simulated evaluator labels good / bad."""
    rl_episodes: int = 20
    """Stage 4: episodes the agent flies alone, rewarded by R_H."""
    participants: int = 3
    """Simulated participants, one server each, one after the other."""
    pace: float = 5.0
    """Sim speed-up (the worker trains in wall time, so more pace = less learning per step)."""
    gusts: bool = False
    """Gusts in the server's sim and the evaluation (default calm air, as the offline cycle's
    default and the seed's demonstrations study)."""
    eval_episodes: int = 100
    """Seeded landings each kept policy is evaluated on after the run (``EVAL_SEED``)."""
    worker_args: str = ""
    """Extra arguments of each server's training worker, e.g. "--select-block 0" (no version
    selection); tests shorten its critic pre-training."""
    timeout_s: float = 1800.0
    """A participant's cycle fails after this many seconds."""
    history: int = DEFAULT_HISTORY
    """Observation history k of the server's run (``col serve --history``; 0: memoryless); the
    people see the bare observation, the policies the features."""

    def __post_init__(self) -> None:
        if min(self.participants, self.demo_episodes, self.intervention_episodes, self.evaluation_episodes,
               self.rl_episodes, self.eval_episodes) < 1:
            raise ValueError("every stage needs at least one episode, and at least one participant")
        if not 0 < self.pace <= 100:  # col serve's --pace
            raise ValueError("--pace must be in (0, 100]")
        if self.history < 0:
            raise ValueError("--history must be >= 0")
        if not self.timeout_s > 0:
            raise ValueError("timeout_s must be > 0")
        try:
            shlex.split(self.worker_args)
        except ValueError as e:
            raise ValueError(f"--worker-args: {e}") from None

    def budget(self) -> dict[str, int]:
        return {"demonstration": self.demo_episodes, "intervention": self.intervention_episodes,
                "evaluation": self.evaluation_episodes, "rl": self.rl_episodes}


@dataclass
class StageRecord:
    stage: str
    episodes: int = 0
    successes: int = 0
    checkpoint: str | None = None
    version: int | None = None
    human_samples: int = 0
    labels: int = 0
    success_rate: float = math.nan
    wait_s: float = 0.0
    latest_checkpoint: str | None = None
    """Actor-critic stages: the newest version, when the kept one (version selection) is older."""
    latest_version: int | None = None
    latest_rate: float = math.nan
    human_min: float = math.nan
    """The run's human minutes at the end of this stage (``GET /api/runs/{id}/human-time``)."""


@dataclass
class ParticipantResult:
    participant: int
    stages: list[StageRecord] = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    switches: list = field(default_factory=list)
    wall_s: float = 0.0


# ---------------------------------------------------------------------------- the people
class People:
    """The simulated human and evaluator of one participant, answering the step stream."""

    def __init__(self, participant: int):
        from col_core.pilots import SimulatedEvaluator, quadrotor_human

        self.participant = participant
        self.human = quadrotor_human(n_actions=4, seed=participant)
        self.evaluator = SimulatedEvaluator()
        self.episode: int | None = None
        self.presses = 0

    def on_obs(self, msg: dict) -> list[dict]:
        """The messages to send for this state."""
        if msg["episode"] != self.episode:
            self.episode = msg["episode"]
            seed = int(np.random.SeedSequence([self.participant, msg["seed"]]).generate_state(1)[0])
            self.human.reset(seed)
            self.evaluator.reset(seed + 1)
        obs = np.asarray(msg["obs"], dtype=np.float32)
        mode, out = msg["mode"], []
        if mode == "demonstration":
            out.append(_input(self.human.act(obs), False, msg["t"]))
        elif mode == "intervention":
            action, human = self.human.supervise(obs, np.asarray(msg["proposal"], dtype=np.float32))
            out.append(_input(action, human, msg["t"]))
        elif mode == "evaluation":
            for label in self.evaluator.watch(obs):
                self.presses += 1
                out.append({"type": "label", "label": "good" if label > 0 else "bad",
                            "client_id": f"p{self.participant}-e{msg['episode']}-t{msg['t']}-{self.presses}"})
        return out

    def episode_label(self, success: bool) -> str:
        """The whole-episode judgement (from the outcome, with the evaluator's flip rate)."""
        return "good" if self.evaluator.finish(None, {"success": success}).episode > 0 else "bad"


def _input(action, takeover: bool, seq: int) -> dict:
    axes = [float(np.clip(a, -1.0, 1.0)) for a in np.asarray(action).reshape(-1)]
    return {"type": "input", "axes": axes, "takeover": bool(takeover), "seq": int(seq), "source": "gamepad",
            "age_ms": 0.0}


# ---------------------------------------------------------------------------- one participant
def run_participant(cfg: LiveCycleConfig, participant: int, work: Path, log=print) -> ParticipantResult:
    from websockets.sync.client import connect

    from app.bench.serverproc import Server

    budget = cfg.budget()
    args = ["--new-run", "--no-viewer", "--switching", "budget", "--budget", str(cfg.demo_episodes),
            str(cfg.intervention_episodes), str(cfg.evaluation_episodes), "--pace", str(cfg.pace),
            "--seed", str(participant), "--history", str(cfg.history)]
    if not cfg.gusts:
        args.append("--no-gusts")
    if cfg.worker_args:
        args += ["--worker-args", cfg.worker_args]
    server = Server(work / f"p{participant}", *args).start()
    res, t0 = ParticipantResult(participant), time.perf_counter()
    try:
        run_id = server.get("/api/state")["run_id"]
        people = People(participant)
        stages = {s: StageRecord(s) for s in STAGES}
        with connect(server.url.replace("http", "ws") + "/ws/control", max_size=1 << 20) as ws:
            inbox = _drain(ws)  # a reader thread keeps the connection (pings) alive while we wait
            ws.send(json.dumps({"type": "subscribe", "steps": True}))
            deadline = time.monotonic() + cfg.timeout_s
            while time.monotonic() < deadline:
                msg = json.loads(inbox.get(timeout=120))
                if msg["type"] == "obs":
                    for out in people.on_obs(msg):
                        ws.send(json.dumps(out))
                    continue
                if msg["type"] != "episode_end" or msg["outcome"] == "aborted":
                    continue
                st = stages[msg["mode"]]
                st.episodes += 1
                st.successes += bool(msg["success"])
                if msg["mode"] == "evaluation":
                    _label_episode(server, msg, people.episode_label(bool(msg["success"])), participant)
                    st.labels = people.presses + st.episodes  # live presses + one label per episode
                if st.episodes == budget[st.stage]:
                    _end_stage(server, run_id, st, work / f"p{participant}")
                    log(f"  p{participant} {st.stage}: {st.episodes} episodes ({st.successes} landed), "
                        f"policy v{st.version} after {st.wait_s:.1f} s wait")
                    if st.stage == "rl":
                        break
                    server.post("/api/sim/resume")
            else:
                raise TimeoutError(f"participant {participant}: the cycle did not finish in {cfg.timeout_s} s")
        res.stats = server.get("/api/stats")
        res.switches = server.get(f"/api/runs/{run_id}/switches")
        res.stages = [stages[s] for s in STAGES]
    finally:
        server.stop()
    res.wall_s = time.perf_counter() - t0
    return res


def _drain(ws) -> queue.Queue:
    """Every message of ``ws`` onto a queue, read by a daemon thread."""
    inbox: queue.Queue = queue.Queue()

    def read():
        try:
            for text in ws:
                inbox.put(text)
        except Exception:  # closed
            pass

    threading.Thread(target=read, name="cycle-live-reader", daemon=True).start()
    return inbox


def _label_episode(server, msg: dict, label: str, participant: int) -> None:
    n = int(msg["steps"])
    k = max(1, min(n, round(2.0 * CONTROL_HZ)))  # the final approach, as the offline cycle credits it
    body = {"label": label, "t_start": n - k, "t_end": n - 1, "client_id": f"p{participant}-ep{msg['episode']}"}
    for _ in range(50):  # the episode's end may not be committed yet (409)
        try:
            server.post(f"/api/episodes/{msg['episode_id']}/labels", body)
            return
        except urllib.error.HTTPError as e:
            if e.code != 409:
                raise
            time.sleep(0.05)
    raise RuntimeError(f"could not label episode {msg['episode_id']}")


def _end_stage(server, run_id: int, st: StageRecord, work: Path) -> None:
    """Pause, wait until the worker has learned the whole stage, keep a copy of its policy."""
    t0 = time.time()
    server.post("/api/sim/pause")
    # The end of the stage's last episode reaches the store a moment after its event: wait for it,
    # or the human samples (and the BC version waited for) would miss that episode.
    deadline = time.time() + 60
    while True:
        episodes = server.get(f"/api/runs/{run_id}/episodes")
        ended = [e for e in episodes if e["ended_at"] is not None]
        if sum(e["mode"] == st.stage and e["outcome"] != "aborted" for e in ended) >= st.episodes:
            break
        if time.time() > deadline:
            raise TimeoutError(f"the {st.stage} stage's episodes never all ended in the store")
        time.sleep(0.1)
    st.human_samples = sum(e["human_steps"] or 0 for e in ended)
    st.human_min = server.get(f"/api/runs/{run_id}/human-time")["total"]["minutes"]
    beat_dir = Path(server.data_dir) / "checkpoints" / f"run-{run_id}"

    def learned():
        cks = server.get(f"/api/runs/{run_id}/checkpoints")
        if st.stage in ("demonstration", "intervention"):  # BC: a final version over all of D_H
            done = [c for c in cks if c["metrics"].get("final") and "ac_updates" not in c["metrics"]
                    and c["metrics"].get("human_steps", c["n_samples"]) >= st.human_samples]
            return done[-1] if done else None
        b = Heartbeat.read(beat_dir)
        if b is not None and b.worker_status is WorkerStatus.AC_IDLE and b.time >= t0 + 1.5 and cks:
            return cks[-1]
        return None

    def keep(ck: dict, name: str) -> str:
        path = work / "snapshots" / f"{st.stage}-{name}-v{ck['version']}.pt"
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ck["path"], path)
        return str(path)

    deadline, ck = time.time() + 600, None
    while ck is None:
        if time.time() > deadline:
            raise TimeoutError(f"the worker did not learn the {st.stage} stage within 600 s")
        time.sleep(0.2)
        ck = learned()
    st.wait_s = time.time() - t0
    champion = ck["metrics"].get("champion_version")  # the version the run keeps (version selection)
    if champion is not None and int(champion) != ck["version"]:
        st.latest_version, st.latest_checkpoint = ck["version"], keep(ck, "latest")
        ck = next(c for c in server.get(f"/api/runs/{run_id}/checkpoints") if c["version"] == int(champion))
    st.version = ck["version"]
    st.checkpoint = keep(ck, "kept")


# ---------------------------------------------------------------------------- evaluation and report
def kept_policy(path: str | Path):
    """A kept checkpoint as a policy of the bare env, flown with the file's own history
    (``col_core.learn.run.load_policy``, as ``col eval`` does)."""
    from col_core.learn.run import load_policy

    return load_policy(Path(path))[0]


def evaluate_stages(res: ParticipantResult, cfg: LiveCycleConfig) -> None:
    from col_core.cycle import EVAL_SEED
    from col_core.envs.quadrotor.landing import QuadrotorLandingEnv
    from col_core.evaluate import evaluate

    for st in res.stages:
        if st.checkpoint is None:
            continue
        out = evaluate(QuadrotorLandingEnv(gusts=cfg.gusts), kept_policy(st.checkpoint), cfg.eval_episodes, EVAL_SEED)
        st.success_rate = 100.0 * out["success_rate"]
        if st.latest_checkpoint is not None:
            out = evaluate(QuadrotorLandingEnv(gusts=cfg.gusts), kept_policy(st.latest_checkpoint),
                           cfg.eval_episodes, EVAL_SEED)
            st.latest_rate = 100.0 * out["success_rate"]


def _mean_se(values) -> tuple[float, float]:
    """``mean_se`` of the values that are not NaN (NaN, NaN when none is)."""
    v = [x for x in values if not math.isnan(x)]
    return mean_se(v) if v else (math.nan, math.nan)


def report(results: list[ParticipantResult], cfg: LiveCycleConfig, command: str, wall_s: float) -> str:
    lines = [f"Cycle-of-Learning through a real server, simulated people, quadrotor ({'gusts' if cfg.gusts else 'calm air'}), "
             f"history k={cfg.history}",
             f"command: {command}",
             f"stages: {cfg.demo_episodes} demonstrations, {cfg.intervention_episodes} interventions, "
             f"{cfg.evaluation_episodes} evaluated, {cfg.rl_episodes} RL episodes; budget switching; pace x{cfg.pace}; "
             f"success over {cfg.eval_episodes} seeded landings after each stage; {len(results)} participants; "
             f"{wall_s:.0f} s", ""]
    head = ("| participant | " + " | ".join(STAGES) + " | RL - stop after interventions | human samples | labels "
            "| human min | jitter p99 ms | overruns |")
    lines += [head, "|" + "---|" * (len(STAGES) + 7)]
    for r in results:
        s = {st.stage: st for st in r.stages}
        gain = s["rl"].success_rate - s["intervention"].success_rate
        lines.append(f"| p{r.participant} | " + " | ".join(f"{s[x].success_rate:.0f}" for x in STAGES)
                     + f" | {gain:+.0f} | {s['intervention'].human_samples} | {s['evaluation'].labels} | "
                     f"{s['rl'].human_min:.2f} | {1000 * (r.stats.get('jitter_p99_s') or math.nan):.1f} | "
                     f"{r.stats.get('overruns')} |")
    cols = []
    for x in STAGES:
        m, se = _mean_se([{st.stage: st for st in r.stages}[x].success_rate for r in results])
        cols.append(f"{m:.1f} ± {se:.1f}")
    gains = [{st.stage: st for st in r.stages}["rl"].success_rate - {st.stage: st for st in r.stages}["intervention"].success_rate
             for r in results]
    gm, gse = _mean_se(gains)
    lines.append("| mean ± s.e. | " + " | ".join(cols) + f" | {gm:+.1f} ± {gse:.1f} | | | | | |")
    newest = [st.latest_rate if st.latest_checkpoint else st.success_rate
              for r in results for st in r.stages if st.stage == "rl"]
    nm, nse = _mean_se(newest)
    lines.append(f"\nafter RL, the newest version instead of the kept one: {nm:.1f} ± {nse:.1f} "
                 f"(per participant {', '.join(f'{x:.0f}' for x in newest)})")
    lines += ["", human_time.table([human_row(results)], "human minutes (flown, watched, labeled: the server's "
                                                         "/api/runs/{id}/human-time) to success after a stage")]
    lines.append("")
    for r in results:
        sw = ", ".join(f"{w['from_mode']}->{w['to_mode']} at episode {w['episode_index']} ({w['reason']})"
                       for w in r.switches)
        train = ", ".join(f"{st.stage} {st.successes}/{st.episodes}" for st in r.stages)
        kept = ", ".join(f"{st.stage} kept v{st.version}" + (f" ({st.success_rate:.0f}%) over newest v{st.latest_version} "
                                                              f"({st.latest_rate:.0f}%)" if st.latest_version else "")
                         for st in r.stages if st.stage in ("evaluation", "rl"))
        lines.append(f"p{r.participant}: switches {sw}; training episodes landed: {train}; {kept}; {r.wall_s:.0f} s")
    return "\n".join(lines)


def human_row(results: list[ParticipantResult]) -> dict:
    """The cycle for ``bench.human_time.table``: per participant, (human minutes, success) after each stage."""
    curves = [[(st.human_min, st.success_rate / 100) for st in r.stages
               if not (math.isnan(st.human_min) or math.isnan(st.success_rate))] for r in results]
    return {"method": "CoL (live cycle)", "curves": curves, "spent": [c[-1][0] for c in curves if c],
            "final": [c[-1][1] for c in curves if c]}


@dataclass(frozen=True)
class LiveCycleBench:
    """The whole cycle through a real server, flown by simulated people."""

    cycle: Annotated[LiveCycleConfig, flat] = LiveCycleConfig()
    first_participant: int = 0
    """Participants are numbered from this one (more of them without redoing the first)."""
    work_dir: str | None = None
    """Where the servers' data goes (default: a temporary folder)."""

    def __post_init__(self) -> None:
        if self.first_participant < 0:
            raise ValueError("--first-participant must be >= 0")


#: ``col bench cycle-live``'s flags: the stage sizes keep their short spellings.
SHOWN = {LiveCycleConfig: every(LiveCycleConfig, demo_episodes=Opt(name="demos"),
                                intervention_episodes=Opt(name="interventions"),
                                evaluation_episodes=Opt(name="evaluations"), rl_episodes=Opt(name="rl"),
                                history=Opt(metavar="K"), worker_args=Opt(metavar="ARGS"))}
SHOWN[LiveCycleConfig].pop("timeout_s")
SHOWN[LiveCycleBench] = every(LiveCycleBench, work_dir=Opt(metavar="DIR"))


def options(argv: list[str] | None = None) -> LiveCycleBench:
    """``col bench cycle-live``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(LiveCycleBench, argv, prog="col bench cycle-live", description=__doc__.split("\n")[0], shown=SHOWN)


def main(argv: list[str] | None = None) -> int:
    a = options(argv)
    cfg = a.cycle
    command = "col bench cycle-live " + shlex.join(argv if argv is not None else sys.argv[1:])
    t0 = time.perf_counter()
    tmp = None if a.work_dir else tempfile.TemporaryDirectory(prefix="col-cycle-")
    work = Path(a.work_dir or tmp.name)
    try:
        results = []
        for participant in range(a.first_participant, a.first_participant + cfg.participants):
            res = run_participant(cfg, participant, work)
            evaluate_stages(res, cfg)
            print("  p%d: %s" % (participant, ", ".join(f"{st.stage} {st.success_rate:.0f}%" for st in res.stages)),
                  flush=True)
            results.append(res)
        print(report(results, cfg, command, time.perf_counter() - t0), flush=True)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0
