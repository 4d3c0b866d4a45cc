"""``python -m app.worker --db URL --run-id N --ckpt-dir DIR``: one live trainer process (one
torch thread, ``nice`` 5, so the sim keeps real time on the same cores); SIGTERM / SIGINT stop it
after publishing what it learnt since the last version."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from dataclasses import replace
from pathlib import Path

import torch

from app.actor_critic import ActorCriticSettings
from app.worker.trainer import LiveTrainer, WorkerConfig
from col_core import vocab

log = logging.getLogger("col.worker")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.worker", description="live BC training worker")
    p.add_argument("--db", required=True, help="SQLAlchemy URL of the store")
    p.add_argument("--run-id", type=int, required=True)
    p.add_argument("--ckpt-dir", type=Path, required=True)
    p.add_argument("--poll", type=float, default=0.1, help="seconds between store polls")
    p.add_argument("--publish-every", type=float, default=0.25, help="seconds between intermediate versions")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--parent-pid", type=int, default=None, help="exit when this process is gone")
    p.add_argument("--ac-pretrain-steps", type=int, default=None,
                   help="critic pre-training updates when the actor-critic phase starts (default: the cycle's 2000)")
    p.add_argument("--advantage", action="store_true",
                   help="train a critic beside BC and publish human_advantage (for --switching advantage)")
    p.add_argument("--ac-updates-per-step", type=float, default=None,
                   help="actor-critic updates per step of each ended episode (default 1)")
    p.add_argument("--select-block", type=int, default=None,
                   help="version selection: Evaluation / RL episodes each new version flies before it is judged "
                        "against the kept one (default 5; 0: publish every version unjudged)")
    p.add_argument("--select-max-episodes", type=int, default=None,
                   help="version selection: episodes after which the sign of the difference decides (default 20; "
                        "equal to --select-block: one block decides)")
    p.add_argument("--select-z", type=float, default=None,
                   help="version selection: standard errors a difference must clear to decide early (default 1.645)")
    p.add_argument("--select-tolerance", type=float, default=None,
                   help="a version is kept if its mean episode return is at least the kept one's minus this "
                        "(default 0: at least as good)")
    p.add_argument("--delay-compensation", type=float, default=None, metavar="S",
                   help="BC imitates the trainer's action S seconds after each observation (their reaction "
                        "delay; default 0.3; 0: the seed's pairs)")
    p.add_argument("--reward-source", choices=vocab.values(vocab.RewardSource), default=None,
                   help="what R_H learns from: good / bad labels (default) or answers to A-or-B (preferences)")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker[%(process)d] %(levelname)s %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    try:
        os.nice(5)  # the sim's real time comes first on shared cores
    except OSError:
        pass
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    from app.store import Store

    ac = ActorCriticSettings()
    if a.ac_pretrain_steps is not None:
        ac = replace(ac, col=replace(ac.col, pretrain_steps=a.ac_pretrain_steps))
    if a.ac_updates_per_step is not None:
        ac = replace(ac, updates_per_step=a.ac_updates_per_step)
    if a.select_block is not None:
        ac = replace(ac, select_block=a.select_block)
    if a.select_tolerance is not None:
        ac = replace(ac, select_tolerance=a.select_tolerance)
    if a.select_max_episodes is not None:
        ac = replace(ac, select_max_episodes=a.select_max_episodes)
    if a.select_z is not None:
        ac = replace(ac, select_z=a.select_z)
    if a.reward_source is not None:
        ac = replace(ac, reward_source=a.reward_source)
    if a.delay_compensation is not None:  # one setting: the BC stage's D_H and the actor-critic's R_E
        ac = replace(ac, delay_compensation=a.delay_compensation)
    cfg = WorkerConfig(a.db, a.run_id, a.ckpt_dir, a.poll, a.publish_every, a.seed, a.parent_pid, ac, a.advantage)
    LiveTrainer(Store(a.db), cfg, stop).run()
    log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
