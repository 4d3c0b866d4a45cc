"""Scripted demonstrators, the simulated human and the simulated evaluator (stand-ins for people)."""

from __future__ import annotations

from col_core.pilots.avoidance import (
    AvoidancePilot,
    AvoidancePilotConfig,
    AvoidanceTakeoverConfig,
    AvoidanceTakeoverRule,
)
from col_core.pilots.base import Pilot, TakeoverRule
from col_core.pilots.evaluator import EpisodeLabels, EvaluatorConfig, SimulatedEvaluator
from col_core.pilots.human import HumanConfig, SimulatedHuman
from col_core.pilots.lunar import (
    LunarHeuristicPilot,
    LunarTakeoverConfig,
    LunarTakeoverRule,
)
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


#: The lander runs at 50 Hz. The heuristic is a high-gain controller with no anticipation, so a
#: person's full 0.2-0.3 s visuomotor delay wrecks it (measured over 50 seeds: mean return -3 at
#: 0.2 s, -45 at 0.3 s); people anticipate, and 0.1 s of effective delay, with the quadrotor
#: participant's hands, gives a fallible demonstrator: mean 218 +- 12 over seeds 0..99 (the
#: clean heuristic: 280), 79% of episodes above 200.
LUNAR_HUMAN = HumanConfig(control_hz=50.0, reaction_delay=0.1)


def lunar_human(seed: int | None = None, config: HumanConfig | None = None) -> SimulatedHuman:
    """The simulated participant for LunarLanderContinuous (gymnasium's heuristic as the plan)."""
    return SimulatedHuman(
        LunarHeuristicPilot(), action_dim=2, config=config or LUNAR_HUMAN,
        takeover=LunarTakeoverRule(), seed=seed,
    )


#: The avoidance task runs at 20 Hz; the participant keeps the default person's 0.3 s delay and
#: hands (measured over seeds 0..49: mean completion 0.92 against the scripted pilot's 0.97).
AVOIDANCE_HUMAN = HumanConfig(control_hz=20.0)


def avoidance_human(seed: int | None = None, config: HumanConfig | None = None) -> SimulatedHuman:
    """The simulated participant for the CyberSteer avoidance task (the depth-image pilot)."""
    return SimulatedHuman(
        AvoidancePilot(), action_dim=1, config=config or AVOIDANCE_HUMAN,
        takeover=AvoidanceTakeoverRule(), seed=seed,
    )


__all__ = [
    "AVOIDANCE_HUMAN",
    "AvoidancePilot",
    "AvoidancePilotConfig",
    "AvoidanceTakeoverConfig",
    "AvoidanceTakeoverRule",
    "HUMAN_QUADROTOR_PILOT",
    "LUNAR_HUMAN",
    "EpisodeLabels",
    "EvaluatorConfig",
    "HumanConfig",
    "LunarHeuristicPilot",
    "LunarTakeoverConfig",
    "LunarTakeoverRule",
    "Pilot",
    "QuadrotorPilot",
    "QuadrotorPilotConfig",
    "QuadrotorTakeoverConfig",
    "QuadrotorTakeoverRule",
    "SimulatedEvaluator",
    "SimulatedHuman",
    "TakeoverRule",
    "avoidance_human",
    "lunar_human",
    "quadrotor_human",
]
