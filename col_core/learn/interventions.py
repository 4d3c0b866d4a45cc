"""Learning from a person who watches the agent and takes over: today's intervention learners
as baselines beside CoL (``col train --algo hg-dagger | rlif``).

- **HG-DAgger** (Kelly et al. 2019): BC on the demonstrations, then the agent flies while the
  person watches; the steps the person flies join the data and BC is refitted after each
  episode. The agent's own steps are never labelled. (The seed's intervention stage is this
  rule with its real-time BC; here it runs with the BC baseline's fit, so the two differ only in
  the learner.)
- **RLIF** (Luo et al. 2024): off-policy RL whose only reward is the person's take-over: the
  agent's transition into the state where the person grabbed the stick gets -1, every other
  transition 0; the task's reward is never used. It runs on ``rlpd``'s learner (50/50 replay of
  the person's steps and the agent's, a LayerNorm critic ensemble, several updates per step), as
  in the paper.

The person is the simulated participant of the env (``registry.supervisor``): the same delayed,
noisy hands and take-over rule as in the protocol sessions. It sees only the current
observation (``history.CurrentObservation``); the learner gets the history features.
"""

from __future__ import annotations

from collections.abc import Callable
import gymnasium as gym
import numpy as np

from col_core.evaluate import evaluate
from col_core.learn.bc import BC
from col_core.learn.demos import Transitions
from col_core.learn.history import CurrentObservation, History
from col_core.learn.trainer import TrainConfig

#: A stored transition: (obs[1, D], action[1, A], reward[1], next_obs[1, D], done[1]).
Transition = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]

TAKEOVER_REWARD = -1.0
"""RLIF's reward on the agent's transition into a take-over (0 on every other transition)."""


class Supervisor:
    """The trainer's intervener: a simulated person watching the agent fly.

    ``(features, agent_action) -> (executed_action, person_in_control)``; ``reset(seed)`` at
    each episode start; ``takeovers`` counts the person's grabs over the whole run."""

    def __init__(self, person, history: History):
        self.person = CurrentObservation(person, history)
        self.takeovers, self._was_human = 0, False

    def reset(self, seed: int) -> None:
        self.person.reset(seed)
        self._was_human = False

    def __call__(self, features: np.ndarray, agent_action: np.ndarray) -> tuple[np.ndarray, bool]:
        action, human = self.person.supervise(features, agent_action)
        self.takeovers += int(human and not self._was_human)
        self._was_human = bool(human)
        return np.asarray(action, dtype=np.float32), bool(human)


def takeover_rewards(human: np.ndarray) -> np.ndarray:
    """RLIF's reward of each step of one episode, from who flew it: -1 on the agent's step whose
    next step the person flew (the transition into the take-over), 0 elsewhere.

    A person's own steps are 0, and so is the agent's last step of an episode."""
    human = np.asarray(human, dtype=bool)
    r = np.zeros(len(human), dtype=np.float32)
    if len(human) > 1:
        r[:-1] = np.where(~human[:-1] & human[1:], TAKEOVER_REWARD, 0.0)
    return r


class TakeoverRelabel:
    """RLIF's relabelling, step by step: holds the agent's last transition back until the next
    step says whether the person took over from it (then its reward is -1, else 0); a person's
    transition gets 0. Feed ``step`` each transition as it happens and ``end`` at the episode's
    end; each returns the transitions to store, ``(transition, human)``, in order."""

    def __init__(self):
        self._held: Transition | None = None

    def step(self, transition: Transition, human: bool) -> list[tuple[Transition, bool]]:
        out = []
        if self._held is not None:
            out.append((_with_reward(self._held, TAKEOVER_REWARD if human else 0.0), False))
            self._held = None
        if human:
            out.append((_with_reward(transition, 0.0), True))
        else:
            self._held = transition
        return out

    def end(self) -> list[tuple[Transition, bool]]:
        held, self._held = self._held, None
        return [] if held is None else [(_with_reward(held, 0.0), False)]


def _with_reward(t: Transition, reward: float) -> Transition:
    return (t[0], t[1], np.array([reward], dtype=np.float32), t[3], t[4])


def run_hg_dagger(env: gym.Env, eval_env: gym.Env, bc: BC, supervisor: Supervisor, expert: Transitions,
                  config: TrainConfig, log: Callable[[dict], None] = lambda row: None) -> dict:
    """HG-DAgger: fit BC on ``expert``, then fly ``config.env_steps`` supervised steps, adding the
    person's steps and refitting after each episode; evaluate every ``eval_every`` steps (at the
    end of the episode that crosses it) and at the end. ``updates_per_step`` and
    ``learning_starts`` do not apply: BC is refitted per episode."""
    obs_data, act_data = [expert.obs], [expert.action]
    bc.set_obs_scaling(expert.obs.mean(0), expert.obs.std(0))
    bc.fit(expert.obs, expert.action)
    steps, human_samples, episode, next_eval = 0, 0, 0, config.eval_every
    evaluate_row = _evaluator(eval_env, bc, config, log)
    evaluate_row("after_pretraining", 0, 0, config.eval_episodes)
    while steps < config.env_steps:
        o, a, n = _supervised_episode(env, bc, supervisor, seed=config.seed * 100_003 + episode,
                                      max_steps=config.env_steps - steps)
        steps, episode = steps + n, episode + 1
        if len(o):
            obs_data.append(o)
            act_data.append(a)
            human_samples += len(o)
            bc.fit(np.concatenate(obs_data), np.concatenate(act_data))
        if steps >= next_eval:
            evaluate_row("training", steps, human_samples, config.eval_episodes)
            next_eval += config.eval_every
    return evaluate_row("final", steps, human_samples, config.final_eval_episodes)


def _supervised_episode(env: gym.Env, bc: BC, supervisor: Supervisor, seed: int, max_steps: int):
    """One episode the agent flies and the person supervises: the person's (obs, action) pairs
    and the number of steps flown."""
    supervisor.reset(seed)
    obs, _ = env.reset(seed=seed)
    human_obs, human_act, n = [], [], 0
    while n < max_steps:
        action, human = supervisor(obs, bc.act(obs))
        if human:
            human_obs.append(obs)
            human_act.append(action)
        obs, _, term, trunc, _ = env.step(action)
        n += 1
        if term or trunc:
            break
    dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    o = np.asarray(human_obs, np.float32).reshape(-1, dim)
    return o, np.asarray(human_act, np.float32).reshape(-1, act_dim), n


def _evaluator(eval_env: gym.Env, bc: BC, config: TrainConfig, log: Callable[[dict], None]):
    def row(phase: str, steps: int, human_samples: int, episodes: int) -> dict:
        res = evaluate(eval_env, bc, episodes, seed=config.eval_seed)
        out = {"phase": phase, "env_steps": steps, "updates": bc.updates, "eval_return": res["mean_return"],
               "eval_se": res["se_return"], "eval_success": res["success_rate"], "human_samples": human_samples}
        log(out)
        return out

    return row
