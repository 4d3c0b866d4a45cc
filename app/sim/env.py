"""The landing task as the sim records it: its id, what a stored step needs to replay exactly
(the model's hash, MuJoCo's full state) and an episode's outcome."""

from __future__ import annotations

import hashlib
from importlib import resources

import mujoco

from col_core.envs.quadrotor.state import mj_state  # noqa: F401  (re-exported: the sim records it)
from col_core.vocab import Outcome

ENV_ID = "col/QuadrotorLanding-v0"


def model_hash() -> str:
    """Hash of the MJCF the env loads and of the MuJoCo version (steps replay only on both)."""
    xml = resources.files("col_core.envs.quadrotor").joinpath("assets/quadrotor.xml").read_bytes()
    return hashlib.sha256(xml + mujoco.__version__.encode()).hexdigest()[:16]


def outcome_of(info: dict, terminated: bool) -> str:
    if info["success"]:
        return Outcome.LANDED.value
    return (Outcome.MISSED if terminated else Outcome.TIMEOUT).value
