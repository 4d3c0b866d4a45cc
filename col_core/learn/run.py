"""One complete offline training run: demonstrations -> algorithm -> evaluations -> files.

Used by ``col train`` and ``col bench learn``. A run directory (under ``data/`` by default)
holds ``config.json``, ``metrics.csv`` (one row per log event), ``checkpoints/*.pt`` (written
atomically: temporary file, then rename) and, if the ``tensorboard`` package is installed,
TensorBoard event files.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import col_core  # noqa: F401  (registers the envs)
from col_core.evaluate import evaluate
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import checkpoint, history_of, learner_of, read_checkpoint, save_checkpoint
from col_core.learn.demos import collect, with_history
from col_core.learn.history import DEFAULT_HISTORY, History, HistoryPolicy
from col_core.learn.interventions import Supervisor, TakeoverRelabel, run_hg_dagger
from col_core.learn.delay import DEFAULT_DELAY_S, reaction_steps, shifted_pairs
from col_core.learn.registry import ALGORITHMS, algo_config, demonstrator, supervisor_person
from col_core.learn.trainer import OffPolicyTrainer, TrainConfig


@dataclass(frozen=True)
class RunConfig:
    """What to train, on what, from which demonstrations."""

    env_id: str = "LunarLanderContinuous-v3"
    """The gymnasium id of the env (``col/...``: this project's tasks)."""
    algo: str = "col"
    """The algorithm, a name of ``registry.ALGORITHMS``."""
    demos: int = 20
    """Demonstration episodes (ignored by algorithms that use none)."""
    demonstrator: str = "clean"
    """"clean" (scripted pilot / heuristic) or "human" (the simulated human)."""
    train: TrainConfig = field(default_factory=TrainConfig)
    algo_overrides: dict = field(default_factory=dict)
    """Fields of the algorithm's config to change, e.g. {"pretrain_steps": 5000} (BC: of
    ``BCConfig.baseline()``, e.g. {"ensemble": 5})."""
    checkpoint_every: int = 10_000
    """Environment steps between checkpoints (and one at the end)."""
    history: int | None = None
    """Observation history k of the learner (``history.py``); None: the env's default
    (``default_history``: 1 on the quadrotor tasks, whose gusts are hidden state; 0 elsewhere)."""
    delay_compensation: float | None = None
    """BC from a person's demonstrations imitates their action this many seconds after each
    observation (``delay.py``); None: ``DEFAULT_DELAY_S`` for people's data on the quadrotor
    tasks (the simulated human, a dataset's human steps), 0 for the scripted pilots, who have
    no delay, and on the other envs (say it there: Lunar's simulated person is 0.1 s)."""
    demos_from: str | None = None
    """Demonstrations from a dataset instead of the demonstrator: ``"minari:<dataset id>"`` (its
    human steps seed R_E and R; its spaces must be the env's). ``demos`` is then ignored."""

    def __post_init__(self) -> None:
        if self.demos_from is not None and not self.demos_from.startswith("minari:"):
            raise ValueError(f"demos_from must be 'minari:<dataset id>', got {self.demos_from!r}")
        if self.algo not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {self.algo!r}; choose from {', '.join(ALGORITHMS)}")
        if self.demos < 0 or self.checkpoint_every < 1:
            raise ValueError("demos >= 0 and checkpoint_every >= 1 required")
        if self.history is not None:
            History(self.history, 1, 1)  # validates k
        if self.delay_compensation is not None:
            reaction_steps(self.delay_compensation, 1.0)  # validates the delay

    @property
    def delay_s(self) -> float:
        """The reaction delay BC compensates: the setting, or the demonstrator's default."""
        if self.delay_compensation is not None:
            return float(self.delay_compensation)
        people = self.demonstrator == "human" or self.demos_from is not None
        return DEFAULT_DELAY_S if people and self.env_id.startswith("col/QuadrotorLanding") else 0.0

    @property
    def k(self) -> int:
        return default_history(self.env_id) if self.history is None else int(self.history)


class RunLog:
    """Appends metric rows to ``metrics.csv`` (and TensorBoard when available)."""

    def __init__(self, out: Path | None):
        self.out, self.rows, self._writer, self._fields = out, [], None, None
        if out is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self._tb = SummaryWriter(str(out / "tb"))
            except Exception:  # tensorboard is optional
                self._tb = None

    def __call__(self, row: dict) -> None:
        self.rows.append(row)
        if self.out is None:
            return
        path = self.out / "metrics.csv"
        fields = sorted({k for r in self.rows for k in r})
        if fields != self._fields:  # new columns: rewrite the file with the wider header
            with open(path, "w", newline="") as f:
                w = csv.DictWriter(f, fields)
                w.writeheader()
                w.writerows(self.rows)
            self._fields = fields
        else:
            with open(path, "a", newline="") as f:
                csv.DictWriter(f, fields).writerow(row)
        if self._tb is not None:
            step = int(row.get("env_steps", row.get("updates", 0)))
            for k, v in row.items():
                if isinstance(v, (int, float)):
                    self._tb.add_scalar(f"{row.get('phase', 'train')}/{k}", v, step)


def default_history(env_id: str) -> int:
    """The observation history k a run on ``env_id`` uses unless told: ``DEFAULT_HISTORY`` on the
    quadrotor landing tasks (gusts are hidden state: docs/learning.md), 0 elsewhere (Lunar is fully
    observed; the avoidance task stacks its own depth frames)."""
    return DEFAULT_HISTORY if env_id.startswith("col/QuadrotorLanding") else 0


def make_envs(env_id: str, k: int):
    """Training and evaluation envs of a run, with history k's features as observations."""
    base = gym.make(env_id)
    history = History.of(base, k)
    return history, history.wrap(base), history.wrap(gym.make(env_id))


def run(config: RunConfig, out: Path | None = None, progress=None) -> dict:
    """Train one run; returns the final evaluation row (and writes files under ``out``)."""
    torch.set_num_threads(1)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(asdict(config), indent=2, default=str))
    history, env, eval_env = make_envs(config.env_id, config.k)
    obs_dim, act_dim = history.feature_dim, history.act_dim
    spec = ALGORITHMS[config.algo]
    expert = steps = None
    if spec.needs_demos:
        steps, summary = _demonstrations(config, history, act_dim)
        expert = steps.only_human()  # D_H; ``steps`` keeps the agent's steps between for delay.py
    log = RunLog(out)
    person = None if spec.supervised is None else Supervisor(
        supervisor_person(config.env_id, act_dim, seed=config.train.seed), history)
    recipe = spec.auto(expert) if spec.auto is not None else config.algo
    if spec.off_policy:
        algo = spec.cls(obs_dim, act_dim, algo_config(recipe, **config.algo_overrides), seed=config.train.seed)
        rlif = spec.supervised == "rlif"
        trainer = OffPolicyTrainer(env, eval_env, algo, config.train,
                                   expert=_rewardless(expert) if rlif else expert,
                                   log=_with_checkpoints(log, algo, out, config, progress, history),
                                   intervener=person, relabel=TakeoverRelabel() if rlif else None)
        final = trainer.run()
    elif spec.supervised == "hg-dagger":
        algo = BC(obs_dim, act_dim, replace(BCConfig.baseline(), **config.algo_overrides), seed=config.train.seed)
        final = run_hg_dagger(env, eval_env, algo, person, expert, config.train,
                              log=_with_checkpoints(log, algo, out, config, progress, history))
    else:
        algo = BC(obs_dim, act_dim, replace(BCConfig.baseline(), **config.algo_overrides), seed=config.train.seed)
        algo.set_obs_scaling(expert.obs.mean(0), expert.obs.std(0))
        d = reaction_steps(config.delay_s, env.metadata.get("render_fps") or 1.0)
        src, dst = shifted_pairs(steps.episode, steps.human, d)
        fit = dict(algo.fit(steps.obs[src], steps.action[dst]), delay_steps=d)
        res = evaluate(eval_env, algo, config.train.final_eval_episodes, seed=config.train.eval_seed)
        final = {"phase": "final", "env_steps": 0, "updates": algo.updates, "eval_return": res["mean_return"],
                 "eval_se": res["se_return"], "eval_success": res["success_rate"], **fit}
        log(final)
    if expert is not None:
        final = dict(final, demo_samples=len(expert), demo_return=sum(s["return"] for s in summary) / len(summary))
    if out is not None:
        save_checkpoint(out / "checkpoints" / "final.pt", checkpoint(algo, history, env_id=config.env_id))
    return dict(final, history=history.k, **({"recipe": recipe} if recipe != config.algo else {}))


def _rewardless(expert):
    """RLIF's demonstrations: the person's steps carry reward 0 (only take-overs are rewarded)."""
    return None if expert is None else replace(expert, reward=np.zeros_like(expert.reward))


def _demonstrations(config: RunConfig, history: History, act_dim: int):
    """Every demonstration step as history features (a dataset's agent steps too: they are a
    human step's past), and a summary per demonstration episode."""
    if config.demos_from is not None:
        from col_core.learn.datasets import minari_transitions

        raw = minari_transitions(config.demos_from.removeprefix("minari:"), gym.make(config.env_id))
        # features over whole episodes (an agent step is a human step's past), then D_H = the human steps
        expert = with_history(raw, history)
        summary = [{"return": float(raw.reward[raw.episode == e].sum())} for e in np.unique(raw.episode)]
        return expert, summary
    pilot = demonstrator(config.env_id, config.demonstrator, act_dim, seed=config.train.seed)
    # demonstrators see the bare env (what a person sees); the learner gets history features
    expert, summary = collect(gym.make(config.env_id), pilot, config.demos, seed=50_000 + config.train.seed)
    return with_history(expert, history), summary


def _with_checkpoints(log: RunLog, algo, out: Path | None, config: RunConfig, progress, history: History):
    last = {"saved": 0}

    def hook(row: dict) -> None:
        log(row)
        steps = int(row.get("env_steps", 0))
        if progress is not None:
            progress(row)
        if out is not None and steps - last["saved"] >= config.checkpoint_every:
            save_checkpoint(out / "checkpoints" / f"step_{steps:08d}.pt",
                            checkpoint(algo, history, env_id=config.env_id))
            last["saved"] = steps

    return hook


def load_policy(path: Path):
    """Rebuild the policy a checkpoint holds (any registered algorithm), ready to fly the bare
    env: ``(policy, env_id)``; a history checkpoint comes as a ``HistoryPolicy``."""
    state = read_checkpoint(path)
    learner, history = learner_of(state, str(path)), history_of(state, str(path))
    return (learner if history.k == 0 else HistoryPolicy(learner, history)), state.get("env_id")
