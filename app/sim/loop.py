"""``SimLoop``: the quadrotor task in real time on its own thread (see the package's docstring)."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from app.control import ControlState
from app.sim.arbitration import acts, arbitrate
from app.sim import commands
from app.sim.checkpoints import CheckpointWatcher, load_for_run
from app.sim.env import ENV_ID, mj_state, model_hash, outcome_of
from app.sim.recorder import Episode, EpisodeRecorder, StoreWriter
from app.sim.switching import LiveAdvantageSwitching
from app.sim.timing import STATS_WINDOW, LoopTimer, quantile
from app.store import StepRecord, Store
from app.worker import load_checkpoint, run_history
from col_core.cycle import EpisodeOutcome, Modality, make_switching
from col_core.envs.quadrotor.landing import ACT_DIM, CONTROL_HZ, OBS_DIM, QuadrotorLandingEnv
from col_core.learn.bc import BC, BCConfig
from col_core.learn.history import DEFAULT_HISTORY, History, HistoryBuffer, HistoryMismatch
from col_core.learn.uncertainty import RequestRule, policy_uncertainty
from col_core.vocab import ACTOR_CRITIC_MODALITIES, Controller, Label, values

log = logging.getLogger("col.sim")

#: Modalities in which the agent explores: its proposal carries Gaussian noise of this std (the
#: offline cycle's evaluation and RL stages, ``col_core.cycle.cycle_col``), so the critic sees
#: actions beside the policy's. The noisy action is the proposal stored and flown.
EXPLORING = ACTOR_CRITIC_MODALITIES
EXPLORATION_SIGMA = 0.1
LABELS = values(Label)
REQUEST_SHOW_S = 3.0
"""How long the HUD asks the person to take over after a request (unless they take over sooner)."""


@dataclass
class SimConfig:
    gusts: bool = True
    control_hz: float = CONTROL_HZ
    flush_every_s: float = 2.0
    checkpoint_poll_s: float = 0.1
    seed: int = 0
    mode: str = "demonstration"
    switching: str = "manual"
    switching_params: dict = field(default_factory=dict)
    """Parameters of the switching function (e.g. the budget's episode counts)."""
    pace: float = 1.0
    """Wall-clock speed-up (1 = real time; tests fly faster than real time)."""
    history: int = DEFAULT_HISTORY
    """Observation history k of a run this sim creates (recorded in its config); a run flown
    again keeps its own (``app.worker.run_history``)."""
    request_rate: float = 0.05
    """Requested interventions: the target share of agent steps on which the agent asks the
    person to take over (``uncertainty.RequestRule``; the trainer changes it live)."""


def episode_summary(ep: Episode, outcome: str, success: bool | None, distance_m: float) -> dict:
    """An ended episode as the HUD's ``last_episode``: its index and id, mode, outcome, success,
    return, steps (all and the person's) and the horizontal distance from the pad's centre."""
    return {"episode": ep.index, "episode_id": ep.ref.id, "mode": ep.mode.value, "outcome": outcome,
            "success": success, "return": round(float(ep.ret), 4), "steps": ep.steps,
            "human_steps": ep.human_steps, "distance_m": round(float(distance_m), 2)}


class SimLoop:
    """The quadrotor task in real time, with a human and an agent sharing the sticks."""

    def __init__(self, store: Store, control: ControlState, config: SimConfig | None = None,
                 viewer=None, loader: Callable | None = None,
                 on_new_run: Callable[[int], None] | None = None, clock=time.perf_counter):
        self.store, self.control = store, control
        self.config = config or SimConfig()
        self.viewer = viewer
        self.on_new_run = on_new_run
        self.clock = clock
        if not self.config.pace > 0:
            raise ValueError("pace must be > 0")
        sim_dt = 1.0 / self.config.control_hz
        self.timer = LoopTimer(sim_dt / self.config.pace, sim_dt, clock)
        self.env = QuadrotorLandingEnv(gusts=self.config.gusts)
        self.model_hash = model_hash()
        self.writer = StoreWriter(store)
        self.recorder = EpisodeRecorder(self.writer, clock, self.config.flush_every_s)
        self.loader = loader or load_checkpoint
        self.watcher = CheckpointWatcher(store, self.config.checkpoint_poll_s, self.loader)
        self.mode = Modality(self.config.mode)
        if self.mode not in commands.MODES:
            raise ValueError(f"mode must be one of {[m.value for m in commands.MODES]}")
        self.switching = self._make_switching(self.config.switching)
        self._commands: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.paused = False
        self.run_id: int | None = None
        self.history: list[EpisodeOutcome] = []
        self.recent = deque(maxlen=10)
        self.last_outcome: str | None = None
        self.last_episode: tuple | None = None
        """How the previous episode ended: (its ``EpisodeRef``, ``episode_summary``), for the page's
        end-of-episode message (the store id is filled in by the writer thread)."""
        self.episode_count = 0
        self.policy_version: int | None = None
        self.policy_latency_s: float | None = None
        self._policy_since: float | None = None
        """When the flying version arrived (monotonic; None: none has arrived for this run)."""
        self.latencies: deque[float] = deque(maxlen=100)
        self.run_history = History(self.config.history, OBS_DIM, ACT_DIM)
        """The observation history of the run flown (its config; ``_use_run``)."""
        self._features = HistoryBuffer(self.run_history)
        """The agent's input, kept per episode from the bare observations and the executed actions."""
        self._actor = self._fresh_actor()
        self._last_seq: int | None = None
        self.input_latency: deque[float] = deque(maxlen=STATS_WINDOW)
        self.first_motion: dict | None = None
        self._snapshot: dict = {}
        self._listeners: list[Callable[[dict], None]] = []
        self._noise_rng = np.random.default_rng(self.config.seed)
        self._next_proposal: tuple[int | None, np.ndarray] | None = None
        self.switch_count = 0
        self.requests = RequestRule(self.config.request_rate)
        """When the agent asks for help (requested interventions): its uncertainty's recent
        values and the trainer's target rate."""
        self.uncertainty: float | None = None
        """The agent's uncertainty at the last step it flew in requested-intervention mode."""
        self._asked_at: int | None = None
        """The episode step of the standing request (None: none, or the person answered it)."""
        self.episode_requests = 0

    @property
    def episode(self) -> Episode | None:
        """The open episode (None between an episode's end and the next one's start)."""
        return self.recorder.episode

    # ------------------------------------------------------------------ lifecycle
    def start(self, run_id: int | None = None, run_name: str | None = None) -> None:
        if run_id is None:
            run_id = self._create_run(run_name)
        self._use_run(run_id)
        self._thread = threading.Thread(target=self._loop, name="col-sim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop; the open episode's steps are committed (it stays open: a graceful
        shutdown ends it as "aborted")."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._abort_episode()
        self.watcher.stop()
        self.writer.flush()
        self.writer.close()

    def _make_switching(self, kind: str):
        """A switching function by name; "advantage" only if the server started with it (its
        worker trains the critic from the first demonstration on)."""
        params = self.config.switching_params if kind == self.config.switching else {}
        if kind == "advantage":
            if self.config.switching != "advantage":
                raise ValueError("advantage switching needs a critic from the first demonstration: start the "
                                 "server with --switching advantage")
            self.watcher.read_advantage = True
            return LiveAdvantageSwitching(lambda: self.watcher.advantage, **params)
        return make_switching(kind, **params)

    def add_listener(self, fn: Callable[[dict], None]) -> None:
        """Call ``fn(event)`` on the loop thread for each ``obs`` / ``episode_end`` event; it must
        not block (hand the event to another thread)."""
        with self._lock:
            self._listeners = [*self._listeners, fn]

    def remove_listener(self, fn: Callable[[dict], None]) -> None:
        with self._lock:
            self._listeners = [f for f in self._listeners if f is not fn]

    def _emit(self, event: dict) -> None:
        for fn in self._listeners:
            try:
                fn(event)
            except Exception:
                log.exception("step listener failed")

    def _set_mode(self, new: Modality, reason: str) -> None:
        """Change the modality and log the switch (no-op if unchanged)."""
        if new is self.mode:
            return
        old, self.mode = self.mode, new
        self.switch_count += 1
        store, run_id, index = self.store, self.run_id, self.episode_count
        self.writer.call(lambda: store.add_switch(run_id=run_id, episode_index=index, from_mode=old.value,
                                                  to_mode=new.value, reason=reason),
                         f"the switch {old.value} -> {new.value} at episode {index} of run {run_id}")
        log.info("run %s: %s -> %s at episode %d (%s)", run_id, old.value, new.value, index, reason)

    # ------------------------------------------------------------------ commands (any thread)
    def submit(self, cmd: commands.Command, wait: float = 2.0) -> dict:
        """Queue ``cmd`` for the loop thread and wait for it to run; return the new state."""
        if not isinstance(cmd, commands.Command):
            raise TypeError(f"not a sim command: {cmd!r}")
        if isinstance(cmd, commands.SetSwitching):
            self._make_switching(cmd.kind)  # validates
        done = threading.Event()
        self._commands.put((cmd, done))
        if self._thread is None or not self._thread.is_alive():
            self._run_commands()
        done.wait(wait)
        return self.state()

    def command(self, name: str, value=None, wait: float = 2.0) -> dict:
        """``submit`` in the routes' words: ``command("mode", "rl")`` is ``submit(SetMode(Modality.RL))``."""
        return self.submit(commands.from_name(name, value), wait)

    def _run_commands(self) -> None:
        while True:
            try:
                cmd, done = self._commands.get_nowait()
            except queue.Empty:
                return
            try:
                self._run_command(cmd)
            finally:
                done.set()

    def _run_command(self, cmd: commands.Command) -> None:
        match cmd:
            case commands.Pause():
                self.paused = True
            case commands.Resume():
                self.paused = False
                self.timer.clear_rtf()
            case commands.Reset():
                self._abort_episode()
            case commands.SetMode(mode):
                if mode is not self.mode:
                    self._abort_episode()
                self._set_mode(mode, "manual")
            case commands.SetSwitching(kind):
                self.switching = self._make_switching(kind)
            case commands.SetRequestRate(rate):
                self.requests.rate = rate
            case commands.LiveLabel(label, client_id, user_id):
                self.recorder.label(label, client_id, user_id, self.config.control_hz)
            case commands.NewRun(name):
                self._abort_episode()
                self._use_run(self._create_run(name))
                if self.on_new_run is not None:
                    self.on_new_run(self.run_id)

    def label(self, label: str, client_id: str | None = None, user_id: int | None = None,
              wait: float = 2.0) -> dict:
        """A live good / bad press: labels the steps ``LIVE_WINDOW_S`` before now."""
        if label not in LABELS:
            raise ValueError(f"label must be one of {LABELS}")
        return self.submit(commands.LiveLabel(label, client_id, user_id), wait)

    # ------------------------------------------------------------------ runs and episodes
    def _create_run(self, name: str | None) -> int:
        name = name or time.strftime("run-%Y%m%d-%H%M%S")
        cfg = {"gusts": self.config.gusts, "control_hz": self.config.control_hz, "seed": self.config.seed,
               "model_hash": self.model_hash, "learner": "bc-realtime", "history": int(self.config.history)}
        return self.store.create_run(name=name, env_id=ENV_ID, config=cfg)

    def _use_run(self, run_id: int) -> None:
        self.run_id = run_id
        self.history.clear()
        self.recent.clear()
        self.last_episode = None
        self.episode_count = len(self.store.episodes(run_id))
        self.requests = RequestRule(self.requests.rate)  # a new policy: its own uncertainties
        self.run_history = run_history(self.store.get_run(run_id))
        if self.run_history.k != self.config.history:
            log.warning("run %d flies with its own history k=%d (k=%d applies to new runs)",
                        run_id, self.run_history.k, self.config.history)
        self._features = HistoryBuffer(self.run_history)
        ck = self.store.latest_checkpoint(run_id)
        self._actor, self.policy_version = self._fresh_actor(), None
        rejected = None
        if ck is not None:
            try:
                self._actor, _ = load_for_run(self.loader, ck.path, self.run_history, f"checkpoint v{ck.version}")
                self.policy_version = ck.version
            except HistoryMismatch as e:
                rejected = (ck.version, ck.path, str(e))
            except Exception:
                log.exception("could not load checkpoint %s", ck.path)
        # the latency of the last run's last version says nothing about this one
        self.policy_latency_s, self._policy_since = None, None
        self.watcher.watch(run_id, self.policy_version if self.policy_version is not None else -1, self.run_history)
        if rejected is not None:
            self.watcher.reject(*rejected)

    def _fresh_actor(self):
        """The untrained policy each run starts from (the seed: "each from a random policy")."""
        return BC(self.run_history.feature_dim, ACT_DIM, BCConfig.realtime(), seed=self.config.seed).actor

    def _start_episode(self) -> None:
        index = self.episode_count
        seed = self.config.seed * 100_003 + index
        obs, _ = self.env.reset(seed=seed)
        self._features.reset(obs)
        self.recorder.begin(run_id=self.run_id, index=index, mode=self.mode, seed=seed, obs=obs,
                            model_hash=self.model_hash, policy_version=self.policy_version,
                            input_since=self.control.clock())
        self.episode_count += 1
        self._asked_at, self.episode_requests = None, 0
        self._noise_rng = np.random.default_rng([self.config.seed, index])
        self._announce(obs, new_episode=True)
        if self.viewer is not None:
            try:
                self.viewer.update_many(self.env.frames, new_episode=True)
            except Exception:
                log.exception("viewer update failed")

    def _abort_episode(self) -> None:
        """End the open episode, if any, as "aborted" (it keeps its steps)."""
        if self.episode is not None:
            self._end_episode("aborted", success=None, distance_m=float(np.hypot(*self.episode.obs[:2])))

    def _end_episode(self, outcome: str, success: bool | None, distance_m: float) -> None:
        """``distance_m``: the drone's horizontal distance from the pad's centre at the end."""
        ep = self.recorder.end(outcome, success, final_mj_state=mj_state(self.env))
        self.last_outcome = outcome
        self.last_episode = (ep.ref, episode_summary(ep, outcome, success, distance_m))
        self._emit({"type": "episode_end", "episode": ep.index, "mode": ep.mode.value, "outcome": outcome,
                    "success": success, "steps": ep.steps, "episode_id": ep.ref.id})
        if outcome != "aborted":
            self.recent.append(bool(success))
            self.history.append(EpisodeOutcome(ep.mode, bool(success), ep.human_steps))
            new = self.switching.next_modality(self.mode, self.history)
            if new is not self.mode:
                self._set_mode(new, self.switching.reason(self.mode, self.history))  # a SwitchingFunction

    # ------------------------------------------------------------------ the loop
    def _loop(self) -> None:
        torch.set_num_threads(1)
        self.timer.restart()
        while not self._stop.is_set():
            self._run_commands()
            if self.paused:
                time.sleep(0.02)
                self.timer.restart()
                continue
            now = self.timer.begin()
            try:
                self._tick(now)
            except Exception:
                log.exception("sim tick failed; resetting the episode")
                self._abort_episode()
            wait = self.timer.end(now)
            if wait > 0:
                self._stop.wait(wait)

    def tick(self) -> None:
        """One control step now, on the caller's thread (only while the loop thread is not running)."""
        if self._thread is not None and self._thread.is_alive():
            raise RuntimeError("the loop thread is running")
        if self.run_id is None:
            self._use_run(self._create_run(None))
        self._run_commands()
        self._tick(self.clock())

    def _swap_policy(self) -> None:
        new = self.watcher.take()
        if new is None:
            return
        self._actor, meta = new
        self.policy_version = meta["version"]
        self._policy_since = time.monotonic()
        data_time = meta.get("data_time")
        if data_time is not None:
            committed = self.writer.commit_time_of(data_time)
            if committed is not None:
                self.policy_latency_s = max(0.0, time.time() - committed)
                self.latencies.append(self.policy_latency_s)

    def features(self) -> np.ndarray:
        """The agent's input for the state about to be acted on: the run's history features of
        this episode's bare observations and executed actions (``HistoryBuffer``)."""
        return self._features.features()

    def _proposal(self, obs: np.ndarray) -> np.ndarray:
        """The agent's action for the current state, whose bare observation is ``obs`` (with
        exploration noise in Evaluation and RL); the actor sees ``features()``."""
        with torch.no_grad():
            a = self._actor.act(self.features()).astype(np.float32)
        if self.mode in EXPLORING:
            a = np.clip(a + EXPLORATION_SIGMA * self._noise_rng.standard_normal(len(a)), -1.0, 1.0)
        return a.astype(np.float32)

    def _announce(self, obs: np.ndarray, new_episode: bool = False) -> None:
        """Compute the proposal for the state about to be acted on and tell the listeners (also
        at every control tick while a demonstration waits for the person, who watches that state:
        ``waiting``)."""
        ep = self.episode
        proposal = self._proposal(obs)
        self._next_proposal = (self.policy_version, proposal)
        if self._listeners:
            self._emit({"type": "obs", "episode": ep.index, "seed": ep.seed, "t": ep.steps, "mode": ep.mode.value,
                        "new_episode": new_episode, "waiting": ep.waiting, "obs": [float(x) for x in obs],
                        "proposal": [float(x) for x in proposal], "policy_version": self.policy_version})

    def _tick(self, now: float) -> None:
        self._swap_policy()
        if self.episode is None:
            self._start_episode()
        ep = self.episode
        first_motion = ep.waiting
        if ep.waiting:  # a demonstration no one has flown yet: no step until the person acts
            sample, fresh = self.control.current()
            if not (fresh and acts(sample)):
                self._publish(ep.obs, None, sample, fresh)
                self._announce(ep.obs)
                return
            ep.waiting = False
            # when the drone first moves, on the wall clock (``col bench browser`` compares it
            # with the browser's): the input's arrival, this step's start
            wall = time.time()
            self.first_motion = {"episode": ep.index, "step": wall,
                                 "input_received": wall - (self.control.clock() - sample.received)}
        obs = ep.obs
        cached, self._next_proposal = self._next_proposal, None
        if cached is not None and cached[0] == self.policy_version:
            proposal = cached[1]  # the one announced (a newer policy recomputes it)
        else:
            proposal = self._proposal(obs)
        sample, fresh = self.control.current()
        decision = arbitrate(self.mode, sample, fresh, ep.input_since, proposal)
        action, controller = decision.action, decision.controller
        if decision.human and sample.seq != self._last_seq:
            self.input_latency.append(self.control.clock() - sample.received)
            self._last_seq = sample.seq
        requested = self._ask(ep, controller, decision.stalled)
        handover = self.recorder.hand_to(controller, stalled=decision.stalled)
        state = mj_state(self.env)
        obs2, reward, terminated, truncated, info = self.env.step(action)
        wall = time.time()
        self.recorder.record(StepRecord(
            t=ep.steps, wall_time=wall, obs=obs, action=action, agent_action=proposal,
            controller=controller, reward=float(reward), terminated=bool(terminated),
            truncated=bool(truncated), handover=handover, mj_state=state,
            gust=np.asarray(info["gust"], dtype=np.float32), stalled=decision.stalled, requested=requested), obs2)
        self._features.step(action, obs2)  # the executed action, whoever flew it
        if self.viewer is not None:
            try:
                self.viewer.update_many(self.env.frames, controller=controller, traced=first_motion)
            except Exception:
                log.exception("viewer update failed")
        self._publish(obs2, controller, sample, decision.fresh)
        if terminated or truncated:
            self._end_episode(outcome_of(info, terminated), success=bool(info["success"]),
                              distance_m=float(info["r_horizontal"]))
            if not self._stop.is_set():
                self._start_episode()  # its first state is shown (and announced) before anyone acts
        else:
            self.recorder.flush_if_due()
            self._announce(obs2)

    def _ask(self, ep: Episode, controller: str, stalled: bool) -> bool:
        """Requested interventions: whether the agent asks for help at this step (its uncertainty
        at the state about to be acted on tops the rule's threshold); the person flying answers
        a standing request."""
        if self.mode is not Modality.REQUESTED_INTERVENTION:
            return False
        if controller == Controller.HUMAN.value:
            self._asked_at = None
            return False
        if stalled:
            return False
        self.uncertainty = policy_uncertainty(self._actor, self.features())
        if not self.requests.update(self.uncertainty):
            return False
        self._asked_at = ep.steps
        self.episode_requests += 1
        return True

    def help_requested(self) -> bool:
        """Whether the HUD asks the person to take over now (a request of the last ``REQUEST_SHOW_S``)."""
        ep = self.episode
        return (ep is not None and self._asked_at is not None
                and ep.steps - self._asked_at < REQUEST_SHOW_S * self.config.control_hz)

    # ------------------------------------------------------------------ state for the HUD
    def _publish(self, obs, controller, sample, fresh) -> None:
        ep = self.episode
        snap = {
            "controller": controller,
            "episode": ep.index if ep else None,
            "step": ep.steps if ep else 0,
            "pad": [float(obs[12]), float(obs[13]), float(obs[14])],
            "position": self.env.drone_position().round(3).tolist(),
            "input_fresh": bool(fresh),
            "input_source": sample.source if sample is not None else None,
            "takeover": bool(fresh and sample.takeover),
            "help_requested": self.help_requested(),
        }
        with self._lock:
            self._snapshot = snap

    def state(self) -> dict:
        with self._lock:
            snap = dict(self._snapshot)
        ep = self.episode
        rejected = self.watcher.rejected  # a version refused for its history (it does not fly)
        out = {
            "type": "state",
            "mode": self.mode.value,
            "switching": self.switching.kind,
            "controller": snap.get("controller", "agent"),
            "paused": self.paused,
            "run_id": self.run_id,
            "episode": ep.index if ep else snap.get("episode"),
            "episode_id": ep.ref.id if ep else None,
            "step": ep.steps if ep else 0,
            "policy_version": self.policy_version,
            "policy_latency_s": self.policy_latency_s,
            # how long the flying version has flown: a latency is news only just after it arrived
            "policy_age_s": None if self._policy_since is None else time.monotonic() - self._policy_since,
            "history": self.run_history.k,
            "policy_history": self.run_history.k,  # a version of another k is never flown
            "policy_error": rejected["error"] if rejected else None,
            "policy_rejected_version": rejected["version"] if rejected else None,
            "recent_successes": list(self.recent),
            "last_outcome": self.last_outcome,
            "input_fresh": snap.get("input_fresh", False),
            "input_source": snap.get("input_source"),
            "takeover": snap.get("takeover", False),
            # requested interventions: the agent asks the person to take over (the HUD's prompt)
            "help_requested": snap.get("help_requested", False),
            "request_rate": self.requests.rate,
            "uncertainty": self.uncertainty,
            "requests": self.episode_requests,
            "input_rate_hz": self.control.rate_hz(),
            "pad": snap.get("pad", [-1.0, -1.0, 0.0]),
            "position": snap.get("position", [0.0, 0.0, 0.0]),
            "rtf": self.timer.rtf(),
            "dropped_writes": self.writer.dropped,  # recorded data the store never got
            "store_queue": self.writer.pending,  # writes queued for the store, not yet committed
            # a demonstration that waits for the person's first move (nothing is recorded yet)
            "waiting_for_person": bool(ep is not None and ep.waiting),
            "stalled_steps": ep.stalled_steps if ep else 0,
            "human_steps": ep.human_steps if ep else 0,  # a flown episode: the page asks before aborting it
            "last_episode": None if self.last_episode is None else {**self.last_episode[1],
                                                                    "episode_id": self.last_episode[0].id},
        }
        return out

    def stats(self) -> dict:
        return {
            **self.timer.stats(),
            "input_latency_median_s": quantile(self.input_latency, 0.5),
            "input_latency_p99_s": quantile(self.input_latency, 0.99),
            "policy_latency_median_s": quantile(self.latencies, 0.5),
            "rtf": self.timer.rtf(),
            "store_errors": self.writer.errors,
            "dropped_writes": self.writer.dropped,
            # the last demonstration's first step, wall times (s): its input arrived, the step
            # began; the viewer stamps when it sent that step's first pose (``traced_push_time``)
            "first_motion": self.first_motion,
        }

