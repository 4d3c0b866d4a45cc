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

import argparse
import sys
import time


def run_one(args) -> dict:
    """One seed: data, fit, errors on the held-out episodes."""
    seed, train_episodes, test_episodes, fit_steps, ddpg_episodes = args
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


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.learn import save
    from col_core.bench.runner import command_line

    p = argparse.ArgumentParser(prog="col bench morphing", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--train-episodes", type=int, default=20)
    p.add_argument("--test-episodes", type=int, default=5)
    p.add_argument("--fit-steps", type=int, default=1000)
    p.add_argument("--ddpg-episodes", type=int, default=0,
                   help="then DDPG on the learned model for this many 200-step episodes (0: none; the seed: 900, 1500)")
    p.add_argument("--no-save", action="store_true")
    a = p.parse_args(argv)
    if min(a.seeds, a.train_episodes, a.test_episodes, a.fit_steps) < 1:
        p.error("budgets must be >= 1")
    t0 = time.perf_counter()
    results = [run_one((s, a.train_episodes, a.test_episodes, a.fit_steps, a.ddpg_episodes)) for s in range(a.seeds)]
    print(render(results, command_line("morphing", argv), a))
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    if not a.no_save:
        print(f"  saved {save(results, 'morphing')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
