"""The ``col`` command.

It sits at the top of the dependency graph: its subcommands call into ``col_core`` (and, from
the web-app issue on, into ``app``), while ``col_core`` imports nothing of ``app``.

Subcommands:
    col serve       the trainer web app (FastAPI on 127.0.0.1:8000, viser view, store, worker);
                    sign-in is on whenever the host is not loopback (app/serve.py, its options
                    generated from ServeConfig)
    col users       who may sign in: add (prints the token once), list, revoke, revoke-token
    col fly         fly the quadrotor task with the scripted pilot (or the simulated human) and
                    print each episode's outcome; the main job until the web app exists
    col bench env   simulation speed: control steps/s, real-time factor, overhead over mj_step
    col bench pilots  success rates / returns of the scripted pilots and simulated humans
    col train       train one algorithm on one env from demonstrations (checkpoints, CSV under data/;
                    app/train.py, its options generated from RunConfig and TrainConfig)
    col eval        evaluate a checkpoint over seeded episodes
    col bench learn the seed's learning comparisons (lunar, quadrotor, throughput tables)
    col sweep       hyper-parameter search over a run's configs with Ray Tune and ASHA (extra col[ray])
    col bench label many remote labelers at once while the trainer flies (labels stored once, latency, jitter)
    col export      a run out of the store: Minari, LeRobot v3, CSV, parquet (docs/data.md)
    col import      a Minari dataset into the store as a new run of demonstrations

The command lines of serve, train, sweep, fly, eval and every bench are generated from config
dataclasses (``col_core/cli.py``: each default in one place, its help the field's docstring);
users, tls-selfsigned, export and import are argparse subcommands here.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

import tyro

if TYPE_CHECKING:
    from app.store.rows import UserRow


def _speed(v: float | None) -> str:
    return "  none  " if v is None else f"{v:.2f} m/s"


def _fly(argv: list[str]) -> int:
    from col_core.cli import parse
    from col_core.evaluate import FlyConfig, fly_quadrotor

    c = parse(FlyConfig, argv, prog="col fly", description="Fly the quadrotor task and print each outcome.")
    summary = fly_quadrotor(
        c,
        on_episode=lambda i, info, n: print(
            f"episode {i:3d}: {'landed' if info['success'] else 'missed'}  steps {info['step']:3d}  "
            f"offset {info['r_horizontal']:.2f} m  touchdown {_speed(info['touchdown_speed'])}  "
            f"contact {info['contact']}  reward {info['reward']:.3f}",
            flush=True,
        ),
    )
    print(
        f"{c.pilot} pilot, gusts {'on' if c.gusts else 'off'}, {c.actions} actions: "
        f"{summary['successes']}/{summary['episodes']} landed ({100 * summary['success_rate']:.1f}%), "
        f"mean reward {summary['mean_reward']:.3f}"
    )
    return 0


@dataclass(frozen=True)
class EvalCommand:
    """Evaluate a checkpoint over seeded episodes."""

    checkpoint: Annotated[str, tyro.conf.Positional]
    """A checkpoint file (e.g. a run's ``checkpoints/final.pt``)."""
    env: str | None = None
    """The gymnasium id to evaluate on (default: the env the checkpoint was trained on)."""
    episodes: int = 100
    """Seeded episodes (episode i: seed + i)."""
    seed: int = 10_000
    """Seed of the first episode (``TrainConfig.eval_seed``: the training runs' evaluation states)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError("--episodes must be >= 1")


def _eval(argv: list[str]) -> int:
    from pathlib import Path

    import gymnasium as gym

    import col_core  # noqa: F401
    from col_core.cli import Opt, error, every, parse
    from col_core.evaluate import evaluate
    from col_core.learn.run import load_policy

    args = parse(EvalCommand, argv, prog="col eval",
                 shown={EvalCommand: every(EvalCommand, checkpoint=Opt(metavar="CHECKPOINT"), env=Opt(metavar="ID"))})
    path = Path(args.checkpoint)
    try:
        if not path.is_file():
            raise ValueError(f"no checkpoint at {path}")
        policy, env_id = load_policy(path)  # a history checkpoint flies with its own k
        env_id = args.env or env_id
        if env_id is None:
            raise ValueError("the checkpoint does not name its env: pass --env")
        r = evaluate(gym.make(env_id), policy, args.episodes, seed=args.seed)
    except ValueError as e:
        error("col eval", str(e))
    k = getattr(getattr(policy, "history", None), "k", 0)
    print(f"{path}: {env_id}, history k={k}, {args.episodes} episodes from seed {args.seed}: return {r['mean_return']:.2f} "
          f"+- {r['se_return']:.2f} (s.e.), success {100 * r['success_rate']:.1f}%, "
          f"mean length {r['mean_length']:.1f}")
    return 0


#: Every ``col bench NAME``: a module whose ``main(ARGS)`` parses its own arguments (``col bench NAME
#: --help``) and runs it; registered here and only here.
BENCHES = {
    "env": ("col_core.bench.env_speed", "simulation speed of the quadrotor task"),
    "pilots": ("col_core.bench.pilots", "success rates and returns of the pilots and simulated humans"),
    "learn": ("col_core.bench.learn", "the seed's learning comparisons at a budget that runs here"),
    "cycle": ("col_core.bench.cycle", "the whole cycle (demos, interventions, evaluations, RL) offline"),
    "preferences": ("col_core.bench.preferences", "R_H from A-or-B preferences vs good/bad labels, per simulated teacher"),
    "requests": ("col_core.bench.requests", "the agent asks for help vs the person noticing: AUC, take-over steps, success"),
    "takeover": ("col_core.bench.takeover", "the simulated person's take-over rule as a failure detector: false alarms, hits, lead"),
    "selection": ("col_core.bench.selection", "how often version selection keeps the worse version"),
    "cybersteer": ("col_core.bench.cybersteer", "CyberSteer #1 / #2 vs DDPG on the avoidance task"),
    "onpolicy": ("col_core.bench.onpolicy", "DAPG, PPO, TRPO, GAIL and GCL tables"),
    "pendulum": ("col_core.bench.pendulum", "DDPG with the seed's settings on Pendulum-v1 and its three variants"),
    "morphing": ("col_core.bench.morphing", "the learned wing model's errors and DDPG on it, evaluated on the SMA plant"),
    "tracking": ("col_core.bench.tracking", "PPO+GAE with 20/60/100-episode batches on the strap-down camera tracking task"),
    "serve": ("app.bench.serve", "the web app's latency, jitter, real-time factor and memory"),
    "browser-tls": ("app.bench.browser_tls", "page load, first state, 3D view, key to HUD, take-over in Chromium, https and http"),
    "label": ("app.bench.label", "many remote labelers at once while the trainer flies (auth on)"),
    "cycle-live": ("app.bench.cycle_live", "the whole cycle through a real server, flown by simulated people"),
    "browser": ("app.bench.browser", "what the trainer page's person waits for, in a real browser (loopback)"),
    "export": ("app.bench.export", "export speed (rows/s) of an hour of flying in every format"),
    "attack": ("app.bench.attack", "schemathesis, a websocket fuzzer, large bodies, label storm, flood on a real server"),
}


def _tls_selfsigned(args: argparse.Namespace) -> int:
    from app.tls import DEFAULT_NAMES, self_signed

    cert, key = self_signed(args.dir, args.name or DEFAULT_NAMES, days=args.days)
    print(f"wrote {cert} and {key} (self-signed); serve with: col serve --tls-cert {cert} --tls-key {key}")
    return 0


def _users(args: argparse.Namespace) -> int:
    from app.store import Store, default_url

    with Store(args.db or default_url(args.data_dir)) as store:
        if args.users == "add":
            _, token = store.create_user(name=args.name, role=args.role)
            print(f"user {args.name} ({args.role}) added; its token, shown this once (keep it secret):",
                  file=sys.stderr)  # fmt: skip
            print(token, flush=True)
        elif args.users == "add-token":
            found = [u for u in store.users() if u.name == args.name]
            if not found:
                raise ValueError(f"no user named {args.name!r}")
            token = store.add_token(user_id=found[0].id)
            print(f"new token of {args.name}, shown this once (keep it secret):", file=sys.stderr)
            print(token, flush=True)
        elif args.users == "list":
            print(_users_table(store.users()))
        elif args.users == "revoke":
            n = store.revoke_user(name=args.name)
            print(f"revoked {args.name} and {n} active token(s)")
        else:
            print(f"revoked token {args.prefix} (id {store.revoke_token(prefix_or_id=args.prefix)})")
    return 0


def _users_table(users: list[UserRow]) -> str:
    """``Store.users()`` as a table for the terminal."""
    import time

    when = lambda t: "-" if t is None else time.strftime("%Y-%m-%d %H:%M", time.localtime(t))
    rows = [("name", "role", "created", "status", "tokens (prefix: status, last used)")]
    for u in users:
        toks = ", ".join(f"{t.prefix}: {'revoked' if t.revoked_at else 'active'}, {when(t.last_used_at)}"
                         for t in u.tokens)  # fmt: skip
        rows.append((u.name, u.role, when(u.created_at), "revoked" if u.revoked_at else "active",
                     toks or "-"))  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4] for r in rows)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="col", description="Cycle-of-Learning trainer")
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("serve", help="the trainer web app (--help: its options)")

    tls = sub.add_parser("tls-selfsigned", help="write a self-signed cert.pem and key.pem for col serve --tls-*")
    tls.add_argument("dir", help="directory to write them into (created; an existing pair is not overwritten)")
    tls.add_argument("--name", action="append", default=[], metavar="NAME",
                     help="a DNS name or IP address the certificate is for; repeatable "
                          "(default: localhost, 127.0.0.1, ::1)")  # fmt: skip
    tls.add_argument("--days", type=int, default=365)
    tls.set_defaults(func=_tls_selfsigned)

    usr = sub.add_parser("users", help="who may sign in when auth is on: add, list, revoke")
    usr_sub = usr.add_subparsers(dest="users", required=True)
    store_args = argparse.ArgumentParser(add_help=False)
    store_args.add_argument("--db", default=None, help="SQLAlchemy URL (default: SQLite file <data-dir>/col.db)")
    store_args.add_argument("--data-dir", default="data", help="as for col serve")
    add = usr_sub.add_parser("add", parents=[store_args], help="add a user and print its token (once)")
    add.add_argument("name")
    add.add_argument("--role", choices=("trainer", "labeler", "viewer"), required=True,
                     help="trainer: fly and command the sim; labeler: label episodes; viewer: read only")
    tok = usr_sub.add_parser("add-token", parents=[store_args], help="print a new token of an existing user (once)")
    tok.add_argument("name")
    usr_sub.add_parser("list", parents=[store_args], help="users, roles and token prefixes (never a token)")
    rev = usr_sub.add_parser("revoke", parents=[store_args], help="revoke a user and all of its tokens")
    rev.add_argument("name")
    rvt = usr_sub.add_parser("revoke-token", parents=[store_args], help="revoke one token by its prefix")
    rvt.add_argument("prefix", help="the first 6 characters, as `col users list` shows them")
    usr.set_defaults(func=_users)

    from app.export.cli import add_parsers as export_parsers

    export_parsers(sub, store_args)  # col export minari|lerobot|csv|parquet, col import minari

    sub.add_parser("fly", help="fly the quadrotor task with a scripted pilot and print outcomes (--help: its options)")

    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    for name, (_, text) in BENCHES.items():  # listed here; main() hands their arguments over
        bench_sub.add_parser(name, help=text + " (--help: its options)")

    sub.add_parser("sweep", help="hyper-parameter search with Ray Tune and ASHA (--help: its options)")

    sub.add_parser("train", help="train one algorithm on one env (--help: its options)")

    sub.add_parser("eval", help="evaluate a checkpoint (--help: its options)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) >= 2 and argv[0] == "bench" and argv[1] in BENCHES:
        import importlib

        return int(importlib.import_module(BENCHES[argv[1]][0]).main(argv[2:]) or 0)
    if argv[:1] == ["sweep"]:  # parses its own arguments, like the benches
        from col_core.learn import sweep

        return int(sweep.main(argv[1:]) or 0)
    if argv[:1] == ["serve"]:  # generated from ServeConfig (app/serve.py)
        from app import serve

        return int(serve.main(argv[1:]) or 0)
    if argv[:1] in (["fly"], ["eval"]):  # generated from FlyConfig and EvalCommand
        return (_fly if argv[0] == "fly" else _eval)(argv[1:])
    if argv[:1] == ["train"]:  # generated from RunConfig and TrainConfig (col_core/cli.py)
        from app import train

        return int(train.main(argv[1:]) or 0)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        parser.error(str(exc))
    return 2


if __name__ == "__main__":
    sys.exit(main())
