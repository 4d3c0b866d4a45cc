"""The live training worker (SPEC §2): a process beside the sim that learns from the store.

- ``trainer.py``: ``LiveTrainer`` (D_H from the store, the seed's real-time BC, publishing
  versions) and ``WorkerConfig``;
- ``actor_critic_stage.py``: the evaluation and RL stages live (``LiveTrainer`` inherits it);
- ``checkpoints.py``: ``run_history`` and ``load_checkpoint`` (what the sim flies);
- ``status.py``: the heartbeat ``worker.json`` (``Heartbeat``, ``WorkerStatus``);
- ``supervisor.py``: ``WorkerSupervisor`` (start, restart with backoff, stop);
- ``__main__.py``: ``python -m app.worker``.
"""

from app.worker.checkpoints import LEARNER_FILE, VERSION_FILE, load_checkpoint, run_history
from app.worker.status import HEARTBEAT_FILE, Heartbeat, WorkerStatus
from app.worker.supervisor import WorkerSupervisor
from app.worker.trainer import (
    FIRST_PUBLISH_AFTER,
    KEEP_INTERMEDIATE,
    MIN_PUBLISH_GAP,
    SCALE_REFRESH_UNTIL,
    LiveTrainer,
    WorkerConfig,
)
from col_core.learn.checkpoint import CheckpointError, read_checkpoint
from col_core.learn.scaling import ACTION_STD_FLOOR, STD_FLOOR, obs_scales, rescale_inputs, std_floor

__all__ = ["ACTION_STD_FLOOR", "FIRST_PUBLISH_AFTER", "HEARTBEAT_FILE", "KEEP_INTERMEDIATE", "LEARNER_FILE",
           "MIN_PUBLISH_GAP", "SCALE_REFRESH_UNTIL", "STD_FLOOR", "VERSION_FILE", "CheckpointError", "Heartbeat",
           "LiveTrainer", "WorkerConfig", "WorkerStatus", "WorkerSupervisor", "load_checkpoint", "obs_scales",
           "read_checkpoint", "rescale_inputs", "run_history", "std_floor"]
