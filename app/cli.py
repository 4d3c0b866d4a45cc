"""The ``col`` command.

It sits at the top of the dependency graph: its subcommands call into ``col_core`` (and, from
the web-app issue on, into ``app``), while ``col_core`` imports nothing of ``app``.

Subcommands:
    col fly         fly the quadrotor task with the scripted pilot (or the simulated human) and
                    print each episode's outcome; the main job until the web app exists
    col bench env   simulation speed: control steps/s, real-time factor, overhead over mj_step
    col bench pilots  success rates / returns of the scripted pilots and simulated humans
"""

from __future__ import annotations

import argparse
import shlex
import sys


def _speed(v: float | None) -> str:
    return "  none  " if v is None else f"{v:.2f} m/s"


def _fly(args: argparse.Namespace) -> int:
    from col_core.evaluate import fly_quadrotor

    summary = fly_quadrotor(
        episodes=args.episodes,
        seed=args.seed,
        gusts=not args.no_gusts,
        pilot=args.pilot,
        n_actions=args.actions,
        on_episode=lambda i, info, n: print(
            f"episode {i:3d}: {'landed' if info['success'] else 'missed'}  steps {info['step']:3d}  "
            f"offset {info['r_horizontal']:.2f} m  touchdown {_speed(info['touchdown_speed'])}  "
            f"contact {info['contact']}  reward {info['reward']:.3f}",
            flush=True,
        ),
    )
    print(
        f"{args.pilot} pilot, gusts {'off' if args.no_gusts else 'on'}, {args.actions} actions: "
        f"{summary['successes']}/{summary['episodes']} landed ({100 * summary['success_rate']:.1f}%), "
        f"mean reward {summary['mean_reward']:.3f}"
    )
    return 0


def _bench_env(args: argparse.Namespace) -> int:
    import torch

    from col_core.bench import env_speed

    torch.set_num_threads(1)
    result = env_speed.run(env_speed.EnvBenchConfig(steps=args.steps, rounds=args.rounds))
    print(env_speed.report(result, "col " + shlex.join(sys.argv[1:])))
    return 0


def _bench_pilots(args: argparse.Namespace) -> int:
    from col_core.bench import pilots

    print(pilots.report(pilots.run(args.episodes, args.seed), "col " + shlex.join(sys.argv[1:])))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="col", description="Cycle-of-Learning trainer")
    sub = parser.add_subparsers(dest="command", required=True)

    fly = sub.add_parser("fly", help="fly the quadrotor task with a scripted pilot and print outcomes")
    fly.add_argument("--episodes", type=int, default=10)
    fly.add_argument("--seed", type=int, default=0)
    fly.add_argument("--no-gusts", action="store_true", help="calm air")
    fly.add_argument("--pilot", choices=("scripted", "human"), default="scripted",
                     help="the scripted expert or the simulated human")
    fly.add_argument("--actions", type=int, choices=(2, 3, 4), default=4, help="task variant")
    fly.set_defaults(func=_fly)

    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    env = bench_sub.add_parser("env", help="simulation speed of the quadrotor task")
    env.add_argument("--steps", type=int, default=3000, help="control steps per round")
    env.add_argument("--rounds", type=int, default=5)
    env.set_defaults(func=_bench_env)
    pil = bench_sub.add_parser("pilots", help="success rates and returns of the pilots and simulated humans")
    pil.add_argument("--episodes", type=int, default=100)
    pil.add_argument("--seed", type=int, default=0)
    pil.set_defaults(func=_bench_pilots)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "episodes", 1) < 1:
        parser.error("--episodes must be >= 1")
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        parser.error(str(exc))
    return 2


if __name__ == "__main__":
    sys.exit(main())
