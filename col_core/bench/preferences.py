"""``col bench preferences``: R_H from preferences vs from good / bad labels, per simulated teacher.

What it measures (a proxy; the full "labels until the RL stage reaches the same success" run does
not fit on two shared cores): **how well each reward model orders held-out clips by their true
return** (held-out pair accuracy) against the number of labels, for the good / bad model
(``RewardModel``) and the Bradley-Terry model (``PreferenceRewardModel``), with each simulated
teacher (``TEACHERS``: oracle, noisy, mistaken). A reward model that orders clips right is what
the RL stage needs of R_H; the RL comparison itself stays open (docs/learning.md).

Per seed:

1. **Flights**: ``--episodes`` gusty quadrotor landings by the scripted pilot made clumsy by a
   per-episode action noise (sigma in {0, 0.3, 0.6, 1}) and stick bias, so clips range from clean
   approaches to drifting away; the first 70 % of episodes give training clips, the rest held-out.
   Inputs are the observation-history features (``History(DEFAULT_HISTORY)``), as live.
2. **Clips** of ``--clip-steps`` steps; the true reward is ``landing_rewards`` (the sparse reward
   plus progress to the pad), the unit of returns ``segment_scale`` over the training clips.
3. **Good / bad**: the teacher judges each clip against a reference clip of the median return
   (``teacher_answer(clip, [median])``: "a" good, "b" bad, "same"/"skip" no label), and the label
   goes to every step of the clip (``RewardModel.fit``, labels +-1, equal weights).
   **Preferences**: the teacher answers pairs of training clips; "random" draws the pairs at
   random, "uncertainty" asks in rounds of ``--round`` pairs the most uncertain of ``10 x round``
   random candidates (``uncertainty_scores`` with the current model: P(A > B) nearest 0.5).
4. **Score**: accuracy over ``--test-pairs`` held-out pairs of the sign of the predicted return
   difference (sum of R_H over each clip) against the true one (ties of the truth left out).

Both models: the same ``PairNet`` (64-64 ELU), Adam 1e-3, ``--fit-steps`` updates from scratch
at each budget. One label = one answer (a good/bad label shows one clip; a preference, two).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from col_core.bench.runner import mean_se, parallel
from col_core.cli import Opt, every, parse
from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.envs.quadrotor.landing import ACT_DIM, OBS_DIM
from col_core.learn.history import DEFAULT_HISTORY, History
from col_core.learn.preferences import (
    PreferenceData,
    PreferenceRewardConfig,
    PreferenceRewardModel,
    select_pairs,
    uncertainty_scores,
)
from col_core.learn.reward import RewardModel, RewardModelConfig
from col_core.pilots import QuadrotorPilot
from col_core.pilots.preference_teacher import TEACHERS, PreferenceTeacher, landing_rewards, segment_scale

METHODS = ("good-bad", "pref-random", "pref-uncertainty")
NOISE_LEVELS = (0.0, 0.3, 0.6, 1.0)


@dataclass(frozen=True)
class PreferencesBenchConfig:
    """The bench's budget (module docstring: what each step does)."""

    seeds: int = 5
    """Seeds 0 .. N-1, each with its own flights and clips."""
    teachers: tuple[str, ...] = tuple(TEACHERS)
    """The simulated teachers, each scored on the same clips."""
    budgets: tuple[int, ...] = (25, 50, 100, 200, 400)
    """Label counts at which each reward model is fitted from scratch and scored."""
    episodes: int = 60
    """Flights per seed (70 % training, 30 % held out)."""
    clip_steps: int = 20
    """Steps per clip (about 2 s)."""
    test_pairs: int = 500
    """Held-out pairs of clips each model is scored on."""
    fit_steps: int = 300
    """Adam updates of each fit."""
    round: int = 25
    """Pairs asked per round of the uncertainty queue."""
    workers: int = 1
    """Processes the seeds run in."""

    def __post_init__(self) -> None:
        if min(self.seeds, self.episodes - 1, self.clip_steps, self.test_pairs, self.fit_steps, self.round,
               self.workers, *self.budgets) < 1:
            raise ValueError("--seeds, --clip-steps, --test-pairs, --fit-steps, --round, --workers, budgets >= 1; "
                             "--episodes >= 2")
        if not self.budgets or not self.teachers:
            raise ValueError("--budgets and --teachers need at least one value each")
        if unknown := set(self.teachers) - set(TEACHERS):
            raise ValueError(f"unknown teacher(s) {sorted(unknown)}; known: {', '.join(TEACHERS)}")

    def args(self) -> dict:
        """What ``run_seed`` needs of the budget."""
        return {"episodes": self.episodes, "clip_steps": self.clip_steps, "test_pairs": self.test_pairs,
                "fit_steps": self.fit_steps, "round": self.round, "budgets": list(self.budgets)}


# ----------------------------------------------------------------------------- data
def fly(episodes: int, seed: int, history: History) -> list[dict]:
    """Clumsy scripted landings in gusts: features, actions and true per-step rewards of each."""
    env, rng, out = QuadrotorLandingEnv(gusts=True, n_actions=ACT_DIM), np.random.default_rng(seed), []
    for i in range(episodes):
        pilot = QuadrotorPilot(n_actions=ACT_DIM)
        pilot.reset(seed + i)
        sigma, bias = rng.choice(NOISE_LEVELS), rng.uniform(-0.4, 0.4, ACT_DIM) * rng.integers(0, 2)
        obs, _ = env.reset(seed=100_000 * seed + i)
        o, a, r = [obs], [], []
        while True:
            act = np.clip(pilot.act(obs) + sigma * rng.normal(size=ACT_DIM) + bias, -1, 1).astype(np.float32)
            obs, rew, term, trunc, _ = env.step(act)
            o.append(obs), a.append(act), r.append(rew)
            if term or trunc:
                break
        o, a = np.asarray(o, np.float32), np.asarray(a, np.float32)
        out.append({"features": history.episode_features(o[:-1], a), "action": a,
                    "reward": landing_rewards(o, np.asarray(r))})
    return out


def clips(episodes: list[dict], n: int, steps: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """``n`` random clips (episode index, first step) of ``steps`` steps (episodes long enough)."""
    ok = [i for i, e in enumerate(episodes) if len(e["action"]) >= steps]
    eps = rng.choice(ok, size=n)
    return [(int(e), int(rng.integers(0, len(episodes[e]["action"]) - steps + 1))) for e in eps]


def _clip(episodes, c, steps, key):
    e, s = c
    return episodes[e][key][s:s + steps]


# ----------------------------------------------------------------------------- one run
def run_seed(job: dict) -> list[dict]:
    """One seed: its flights, then ``run_one`` for each teacher."""
    import torch

    torch.set_num_threads(1)
    history = History(DEFAULT_HISTORY, OBS_DIM, ACT_DIM)
    episodes = fly(job["args"]["episodes"], job["seed"], history)
    return [run_one(job["seed"], t, job["args"], episodes, history) for t in job["teachers"]]


def run_one(seed: int, teacher_name: str, a: dict, episodes: list[dict], history: History) -> dict:
    """One seed x teacher: the held-out pair accuracy of every method at every budget."""
    rng = np.random.default_rng(seed + 1)
    n_train = max(1, int(0.7 * len(episodes)))
    train, test = episodes[:n_train], episodes[n_train:]
    H = a["clip_steps"]
    pool = clips(train, 4000, H, rng)
    ret = lambda eps, c: float(_clip(eps, c, H, "reward").sum())
    scale = segment_scale([ret(train, c) for c in pool])
    median = float(np.median([ret(train, c) for c in pool]))
    tests = [(clips(test, 1, H, rng)[0], clips(test, 1, H, rng)[0]) for _ in range(a["test_pairs"])]
    truth = np.array([ret(test, x) - ret(test, y) for x, y in tests])
    keep = truth != 0
    close = keep & (np.abs(truth) <= np.median(np.abs(truth[keep])))  # the harder half
    feats = lambda eps, c: (_clip(eps, c, H, "features"), _clip(eps, c, H, "action"))

    def accuracy(model) -> tuple[float, float]:
        d = np.array([float(np.sum(model(*feats(test, x))) - np.sum(model(*feats(test, y)))) for x, y in tests])
        right = (d > 0) == (truth > 0)
        return float(np.mean(right, where=keep)), float(np.mean(right, where=close))

    out = {"seed": seed, "teacher": teacher_name, "scale": scale, "results": {}}
    for method in METHODS:
        teacher = PreferenceTeacher(TEACHERS[teacher_name], seed=seed + 7, scale=scale)
        out["results"][method] = _budgets(method, train, pool, teacher, median, feats, ret, accuracy, history, a, seed)
    return out


def _budgets(method, train, pool, teacher, median, feats, ret, accuracy, history, a, seed) -> dict[int, float]:
    rng, results = np.random.default_rng(seed + 11), {}
    dim, H = history.feature_dim, a["clip_steps"]
    draw = lambda: pool[int(rng.integers(len(pool)))]  # with replacement: a clip may be shown twice
    data, gb = PreferenceData(dim, ACT_DIM), {"obs": [], "act": [], "y": []}
    asked, model = 0, None
    for budget in sorted(a["budgets"]):
        while asked < budget:
            if method == "good-bad":
                c = draw()
                answer = teacher.answer(_clip(train, c, H, "reward"), [median])
                if answer in ("a", "b"):
                    o, act = feats(train, c)
                    gb["obs"].append(o), gb["act"].append(act), gb["y"].append(1.0 if answer == "a" else -1.0)
                asked += 1
                continue
            n = min(a["round"], budget - asked)
            k = n if model is None or method == "pref-random" else 10 * n
            cand = [(draw(), draw()) for _ in range(k)]
            if len(cand) > n:  # uncertainty: the n candidates the current model is least sure of
                ra = [model.clip_return(*feats(train, x)) for x, _ in cand]
                rb = [model.clip_return(*feats(train, y)) for _, y in cand]
                cand = [cand[i] for i in select_pairs(uncertainty_scores(ra, rb), n)]
            for x, y in cand:
                data.add(*feats(train, x), *feats(train, y), teacher.answer(_clip(train, x, H, "reward"),
                                                                            _clip(train, y, H, "reward")))
            asked += n
            if method == "pref-uncertainty" and len(data):
                model = _fit_pref(data, dim, a, seed)
        results[budget] = accuracy(_fit_gb(gb, dim, a, seed) if method == "good-bad" else _fit_pref(data, dim, a, seed))
    return results


def _fit_pref(data, dim, a, seed):
    m = PreferenceRewardModel(dim, ACT_DIM, PreferenceRewardConfig(fit_steps=a["fit_steps"]), seed=seed)
    _scaling(m, np.concatenate(data.obs) if data.obs else None)
    if len(data):
        m.fit(data)
    return m


def _fit_gb(gb, dim, a, seed):
    m = RewardModel(dim, ACT_DIM, RewardModelConfig(fit_steps=a["fit_steps"]), seed=seed)
    if not gb["y"]:
        return m
    o, act = np.concatenate(gb["obs"]), np.concatenate(gb["act"])
    y = np.concatenate([np.full(len(x), v) for x, v in zip(gb["obs"], gb["y"])])
    _scaling(m, o)
    m.fit(o, act, y, np.ones(len(y)))
    return m


def _scaling(model, obs) -> None:
    if obs is not None and len(obs) > 1:
        model.set_obs_scaling(obs.mean(axis=0), obs.std(axis=0))


# ----------------------------------------------------------------------------- report
def report(runs: list[dict], budgets, command: str, wall_s: float) -> str:
    lines = [f"col bench preferences  (command: {command})"]
    for which, title in ((0, "all held-out pairs"), (1, "the closer half of held-out pairs (|true difference| <= median)")):
        lines += [f"held-out pair accuracy of R_H's clip returns vs the true ones, {title} "
                  "(mean +- s.e. over seeds), by labels",
                  f"{'teacher':<9} {'method':<17} " + " ".join(f"{b:>13}" for b in budgets)]
        for teacher in dict.fromkeys(r["teacher"] for r in runs):
            for method in METHODS:
                cells = []
                for b in budgets:
                    m, se = mean_se(r["results"][method][b][which] for r in runs if r["teacher"] == teacher)
                    cells.append(f"{m:.3f}+-{se:.3f}")
                lines.append(f"{teacher:<9} {method:<17} " + " ".join(f"{c:>13}" for c in cells))
    seeds = sorted({r["seed"] for r in runs})
    lines.append(f"seeds {seeds}; wall {wall_s:.0f} s")
    return "\n".join(lines)


def options(argv: list[str] | None = None) -> PreferencesBenchConfig:
    """``col bench preferences``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(PreferencesBenchConfig, argv, prog="col bench preferences", description=__doc__.splitlines()[0],
                 shown={PreferencesBenchConfig: every(PreferencesBenchConfig, teachers=Opt(choices=tuple(TEACHERS)))})


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.runner import command_line

    a = options(argv)
    t0 = time.perf_counter()
    jobs = [{"seed": s, "teachers": list(a.teachers), "args": a.args()} for s in range(a.seeds)]
    runs = [r for rows in parallel(run_seed, jobs, a.workers) for r in rows]
    print(report(runs, sorted(a.budgets), command_line("preferences", argv), time.perf_counter() - t0))
    return 0
