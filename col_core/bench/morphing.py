"""``col bench morphing``: the seed's learned wing model on the SMA plant's data.

The morphing-wing chapter learns the wing's dynamics (MLP 220-160-130, dropout 0.2) from data
and trains DDPG on that model. This bench does the first half on ``col/MorphingWing-v0``'s
data: for each seed it records ``--train-episodes`` and ``--test-episodes`` (held out, other
seeds) 200-step episodes under held random voltages, fits the model (``--fit-steps`` Adam
steps) and prints the one-step and 200-step (fed its own predictions) RMS errors in deflection
(deg) and temperature (K), next to the error of predicting no change, mean +- s.e. over seeds.
DDPG on the learned model is not built yet (docs/case_studies.md).
"""

from __future__ import annotations

import argparse
import sys
import time


def run_one(args) -> dict:
    """One seed: data, fit, errors on the held-out episodes."""
    seed, train_episodes, test_episodes, fit_steps = args
    import torch

    from col_core.learn.wing_model import WingModel, fit, one_step_error, persistence_error, plant_data, rollout_error

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    model = WingModel()
    losses = fit(model, plant_data(train_episodes, seed=seed), steps=fit_steps, seed=seed)
    held_out = plant_data(test_episodes, seed=10_000 + seed)
    return {"seed": seed, "one_step": one_step_error(model, held_out).tolist(),
            "rollout_200": rollout_error(model, held_out).tolist(), "persistence": persistence_error(held_out).tolist(),
            "final_loss": losses[-1] if losses else None, "wall_s": round(time.perf_counter() - t0, 1)}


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
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.learn import save
    from col_core.bench.runner import command_line

    p = argparse.ArgumentParser(prog="col bench morphing", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--train-episodes", type=int, default=20)
    p.add_argument("--test-episodes", type=int, default=5)
    p.add_argument("--fit-steps", type=int, default=1000)
    p.add_argument("--no-save", action="store_true")
    a = p.parse_args(argv)
    if min(a.seeds, a.train_episodes, a.test_episodes, a.fit_steps) < 1:
        p.error("budgets must be >= 1")
    t0 = time.perf_counter()
    results = [run_one((s, a.train_episodes, a.test_episodes, a.fit_steps)) for s in range(a.seeds)]
    print(render(results, command_line("morphing", argv), a))
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    if not a.no_save:
        print(f"  saved {save(results, 'morphing')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
