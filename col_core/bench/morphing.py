"""``col bench morphing``: the seed's learned wing model on the SMA plant's data.

The morphing-wing chapter learns the wing's dynamics (MLP 220-160-130, dropout 0.2) from data
and trains DDPG on that model. This bench does the first half on ``col/MorphingWing-v0``'s
data: for each seed it records ``--train-episodes`` and ``--test-episodes`` (held out, other
seeds) 200-step episodes under held random voltages, fits the model (``--fit-steps`` Adam
steps) and prints the one-step and 200-step (fed its own predictions) RMS errors in deflection
(deg) and temperature (K), next to the error of predicting no change, mean +- s.e. over seeds.
With ``--ddpg-episodes N``, DDPG (``DDPGConfig.morphing_wing``) then trains on the learned model
(``LearnedWingEnv``) for N 200-step episodes, each with a new random set-point, and its
steady-state error (mean |set-point - deflection| over each episode's last 50 s) is measured on
the learned model and on the physics plant.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Annotated

from col_core.cli import flat, parse


@dataclass(frozen=True)
class MorphingBenchConfig:
    """The bench's budget: data, model fit and (optionally) DDPG on the learned model."""

    seeds: int = 2
    """Seeds 0 .. N-1, each with its own data, model and DDPG."""
    train_episodes: int = 20
    """200-step episodes of plant data under held random voltages that the model is fitted on."""
    test_episodes: int = 5
    """Held-out 200-step episodes (other seeds) the errors are measured on."""
    fit_steps: int = 1000
    """Adam steps of the model fit."""
    ddpg_episodes: int = 0
    """Then DDPG on the learned model for this many 200-step episodes (0: none; the seed: 900, 1500)."""

    def __post_init__(self) -> None:
        if min(self.seeds, self.train_episodes, self.test_episodes, self.fit_steps) < 1:
            raise ValueError("budgets must be >= 1")
        if self.ddpg_episodes < 0:
            raise ValueError("--ddpg-episodes must be >= 0")


def run_one(seed: int, config: MorphingBenchConfig) -> dict:
    """One seed: data, fit, errors on the held-out episodes."""
    train_episodes, test_episodes, fit_steps, ddpg_episodes = (
        config.train_episodes, config.test_episodes, config.fit_steps, config.ddpg_episodes)
    import torch

    from col_core.learn.wing_model import WingModel, fit, one_step_error, persistence_error, plant_data, rollout_error

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    model = WingModel()
    losses = fit(model, plant_data(train_episodes, seed=seed), steps=fit_steps, seed=seed)
    held_out = plant_data(test_episodes, seed=10_000 + seed)
    ddpg = _ddpg(model, ddpg_episodes, seed) if ddpg_episodes else {}
    return {"seed": seed, **ddpg, "one_step": one_step_error(model, held_out).tolist(),
            "rollout_200": rollout_error(model, held_out).tolist(), "persistence": persistence_error(held_out).tolist(),
            "final_loss": losses[-1] if losses else None, "wall_s": round(time.perf_counter() - t0, 1)}


def _ddpg(model, episodes: int, seed: int) -> dict:
    """DDPG (the seed's settings) on the learned model; steady-state error on the model and on the plant."""
    from col_core.envs.morphing import EPISODE_STEPS, MorphingWingEnv
    from col_core.learn.ddpg import DDPG, DDPGConfig
    from col_core.learn.trainer import OffPolicyTrainer, TrainConfig
    from col_core.learn.wing_model import LearnedWingEnv, tracking_error

    algo = DDPG(3, 1, DDPGConfig.morphing_wing(), seed=seed)
    steps = episodes * EPISODE_STEPS
    tc = TrainConfig(env_steps=steps, learning_starts=min(1000, steps), eval_every=steps, eval_episodes=1,
                     final_eval_episodes=1, seed=seed)
    OffPolicyTrainer(LearnedWingEnv(model), LearnedWingEnv(model), algo, tc).run()
    return {"ddpg_episodes": episodes, "error_learned_deg": tracking_error(LearnedWingEnv(model), algo, 5, 20_000),
            "error_plant_deg": tracking_error(MorphingWingEnv(), algo, 5, 20_000)}


def render(results: list[dict], command: str, a) -> str:
    from col_core.bench.runner import mean_se

    lines = [f"Learned wing model (MLP 220-160-130, dropout 0.2) on col/MorphingWing-v0 data: {a.train_episodes} "
             f"training / {a.test_episodes} held-out episodes of 200 s, {a.fit_steps} Adam steps, {len(results)} seeds",
             f"  command: {command}",
             f"  {'RMS error on held-out data':<34} {'deflection (deg)':>18} {'temperature (K)':>18}"]
    for key, name in (("one_step", "one step (1 s)"), ("rollout_200", "200 steps, own predictions"),
                      ("persistence", "one step, predicting no change")):
        (dm, ds), (tm, ts) = (mean_se(r[key][i] for r in results) for i in (0, 1))
        lines.append(f"  {name:<34} {dm:>10.3f} +- {ds:<5.3f} {tm:>10.3f} +- {ts:<5.3f}")
    if results and "error_plant_deg" in results[0]:
        (lm, ls), (pm, ps) = (mean_se(r[k] for r in results) for k in ("error_learned_deg", "error_plant_deg"))
        lines.append(f"  DDPG after {results[0]['ddpg_episodes']} episodes on the learned model, |set-point - deflection| "
                     f"over the last 50 s of 5 episodes: learned model {lm:.2f} +- {ls:.2f} deg, plant {pm:.2f} +- {ps:.2f} deg")
    return "\n".join(lines)


@dataclass(frozen=True)
class MorphingBench:
    """The learned wing model's errors on held-out plant data (and DDPG on it)."""

    bench: Annotated[MorphingBenchConfig, flat] = MorphingBenchConfig()
    save: bool = True
    """Write the results as JSON under data/bench (``--no-save``: print only)."""


def options(argv: list[str] | None = None) -> MorphingBench:
    """``col bench morphing``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(MorphingBench, argv, prog="col bench morphing", description=__doc__.splitlines()[0])


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.learn import save
    from col_core.bench.runner import command_line

    a = options(argv)
    t0 = time.perf_counter()
    results = [run_one(s, a.bench) for s in range(a.bench.seeds)]
    print(render(results, command_line("morphing", argv), a.bench))
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    if a.save:
        print(f"  saved {save(results, 'morphing')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
