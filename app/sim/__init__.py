"""The real-time simulation loop: the quadrotor task paced at its 10.5 Hz control rate.

One thread (``SimLoop``) owns the env. Each tick it
1. runs the commands queued by HTTP routes (``commands.py``: pause, reset, mode, new run, ...),
2. swaps in a newly published policy if the checkpoint watcher has loaded one,
3. asks the agent for its proposal and the control state for the human's input, and picks who
   flies (the modality's rule, below),
4. steps the env, hands the drone's poses to the viewer, and queues the step for the store.

Who flies, by modality (SPEC §1), is ``arbitration.arbitrate``: in Demonstration the human
whenever their input is fresh, otherwise the agent unless the human holds the take-over trigger
(input from before the episode began never counts). A take-over outside Demonstration is
recorded as an intervention (``recorder.py``). In Evaluation the person judges with good / bad
presses (``label()``), stored as labels over the steps ``LIVE_WINDOW_S`` before each press; in
RL the agent learns from R_H (the worker's actor-critic phase). In Evaluation and RL the agent's
action carries exploration noise (``EXPLORATION_SIGMA``).

Every change of modality, by hand or by the switching function, is logged in the store
(``Store.add_switch``) with its reason, and the next episode starts at once (its first
observation is announced to step listeners before anyone acts on it).

Observation history: a run has one k (its config, ``app.worker.run_history``; ``SimConfig.history``
for a run this sim creates). The agent's input is a ``HistoryBuffer`` of the episode's bare
observations and executed actions (whoever flew them), reset at the episode's start: exactly
what the worker rebuilds from the stored steps. The store keeps the bare observations. A
published version trained with another k is refused (logged, ``state()["policy_error"]``) and
the previous policy keeps flying.

Step listeners (``add_listener``) get, on the loop thread, an ``obs`` event for every state
someone is about to act on (the episode's first, then after every step, with the agent's
proposal for it) and an ``episode_end`` event: the websocket streams them to clients that ask
(simulated people, ``app/bench/cycle_live.py``).

Writes never block the loop: ``recorder.py`` queues them for a writer thread, which commits
them in order and counts (``dropped_writes``) and logs any it has to give up. Pacing and its
stats (jitter, compute time, real-time factor) are ``timing.py``'s; ``stats()`` (``hud.py``) adds
the input-to-applied latency of each new human sample.

Changing the modality by hand restarts the episode (an episode has one modality); the cut
episode keeps its committed steps and ends as "aborted", as does one cut by reset or new run.

Where things live (the names other modules use are also importable from ``app.sim`` itself):

- ``loop.py``: ``SimLoop`` and ``SimConfig``, the agent's proposal (``EXPLORING``,
  ``EXPLORATION_SIGMA``), listeners, runs and episodes, the tick;
- ``hud.py``: what the HUD shows (``state``, ``stats``, the tick's ``snapshot``, ``episode_summary``),
  read through ``SimLoop.state()`` and ``SimLoop.stats()``;
- ``help_requests.py``: ``HelpRequests``, requested interventions (the ``RequestRule`` on the
  agent's uncertainty, the standing request shown for ``REQUEST_SHOW_S``);
- ``env.py``: ``ENV_ID`` and what a stored step needs to replay (``model_hash``, ``mj_state``),
  ``outcome_of``;
- ``arbitration.py``: ``arbitrate``, who flies a step and which action is applied (a pure
  function of the modality, the human's input and the agent's proposal), and its ``Decision``;
- ``commands.py``: the commands other threads queue for the loop (``Pause``, ``Resume``,
  ``Reset``, ``SetMode``, ``SetSwitching``, ``NewRun``, ``SetRequestRate``, ``LiveLabel``; ``from_name``), ``MODES``;
- ``recorder.py``: ``EpisodeRecorder`` (the open ``Episode``'s bookkeeping, its step buffer
  and flushes, live labels over ``LIVE_WINDOW_S``) and ``StoreWriter`` (the writer thread);
- ``timing.py``: ``LoopTimer`` (pacing, jitter, compute, real-time factor);
- ``checkpoints.py``: ``CheckpointWatcher``, ``load_for_run``, ``meta_history``;
- ``switching.py``: ``LiveAdvantageSwitching``.
"""

from app.sim.arbitration import Decision, arbitrate
from app.sim.checkpoints import CheckpointWatcher, load_for_run, meta_history
from app.sim.commands import (
    MODES,
    Command,
    LiveLabel,
    NewRun,
    Pause,
    Reset,
    Resume,
    SetMode,
    SetRequestRate,
    SetSwitching,
    from_name,
)
from app.sim.env import ENV_ID, mj_state, model_hash, outcome_of
from app.sim.loop import EXPLORATION_SIGMA, EXPLORING, LABELS, SimConfig, SimLoop
from app.sim.recorder import LIVE_WINDOW_S, Episode, EpisodeRecorder, EpisodeRef, StoreWriter, live_window
from app.sim.switching import LiveAdvantageSwitching
from app.sim.timing import LoopTimer

__all__ = [
    "ENV_ID", "EXPLORATION_SIGMA", "EXPLORING", "LABELS", "LIVE_WINDOW_S", "MODES",
    "CheckpointWatcher", "Command", "Decision", "Episode", "EpisodeRecorder", "EpisodeRef",
    "LiveAdvantageSwitching", "LiveLabel", "LoopTimer", "NewRun", "Pause", "Reset", "Resume",
    "SetMode", "SetRequestRate", "SetSwitching", "SimConfig", "SimLoop", "StoreWriter", "arbitrate", "from_name",
    "live_window", "load_for_run", "meta_history", "mj_state", "model_hash", "outcome_of",
]
