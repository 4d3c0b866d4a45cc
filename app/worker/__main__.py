"""``python -m app.worker --db URL --run-id N --ckpt-dir DIR``: one live trainer process (one
torch thread, ``nice`` 5, so the sim keeps real time on the same cores); SIGTERM / SIGINT stop it
after publishing what it learnt since the last version."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading

import torch

from app.actor_critic import ActorCriticSettings
from app.worker.trainer import LiveTrainer, WorkerConfig
from col_core import vocab
from col_core.cli import Opt, parse
from col_core.learn.col import CoLConfig

log = logging.getLogger("col.worker")


#: The worker's options among its configs' fields (``WorkerConfig``, its ``actor_critic`` and
#: that one's ``col``); defaults and help are the fields'. Every other field keeps its default.
SHOWN = {
    WorkerConfig: {"db_url": Opt(name="db"), "run_id": Opt(), "ckpt_dir": Opt(), "poll": Opt(),
                   "publish_every": Opt(), "seed": Opt(), "parent_pid": Opt(), "advantage": Opt(),
                   "actor_critic": Opt(name="")},
    ActorCriticSettings: {"col": Opt(name=""), "updates_per_step": Opt(name="ac-updates-per-step"),
                          "select_block": Opt(), "select_max_episodes": Opt(), "select_z": Opt(),
                          "select_tolerance": Opt(), "delay_compensation": Opt(metavar="S"),
                          "reward_source": Opt(choices=vocab.values(vocab.RewardSource))},
    CoLConfig: {"pretrain_steps": Opt(name="ac-pretrain-steps",
                                      help="critic pre-training updates when the actor-critic phase starts")},
}


def options(argv: list[str] | None = None) -> WorkerConfig:
    """The worker's command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(WorkerConfig, argv, prog="python -m app.worker", description="live BC training worker",
                 shown=SHOWN)


def main(argv: list[str] | None = None) -> int:
    cfg = options(argv)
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

    LiveTrainer(Store(cfg.db_url), cfg, stop).run()
    log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
