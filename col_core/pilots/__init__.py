"""Scripted demonstrators and the simulated human (stand-ins for people)."""

from __future__ import annotations

from col_core.pilots.base import Pilot, TakeoverRule
from col_core.pilots.human import HumanConfig, SimulatedHuman
from col_core.pilots.quadrotor import (
    QuadrotorPilot,
    QuadrotorPilotConfig,
    QuadrotorTakeoverConfig,
    QuadrotorTakeoverRule,
)

#: How the simulated person flies the quadrotor: the expert's plan, but gentler on the stick,
#: slower to make up their mind about the wind and leaning on only 70% of it.
HUMAN_QUADROTOR_PILOT = QuadrotorPilotConfig(gust_compensation=0.7, gust_filter_tau=0.6, k_pos=0.8)


def quadrotor_human(n_actions: int = 4, seed: int | None = None, config: HumanConfig | None = None) -> SimulatedHuman:
    """The simulated participant for the quadrotor landing task."""
    return SimulatedHuman(
        QuadrotorPilot(HUMAN_QUADROTOR_PILOT, n_actions=n_actions),
        action_dim=n_actions,
        config=config,
        takeover=QuadrotorTakeoverRule(),
        seed=seed,
    )


__all__ = [
    "HUMAN_QUADROTOR_PILOT",
    "HumanConfig",
    "Pilot",
    "QuadrotorPilot",
    "QuadrotorPilotConfig",
    "QuadrotorTakeoverConfig",
    "QuadrotorTakeoverRule",
    "SimulatedHuman",
    "TakeoverRule",
    "quadrotor_human",
]
