"""``col bench takeover``: does the simulated person's take-over rule judge failure?

A person watching the agent should grab the stick when it heads for a failed landing, and let
a landing flight fly. This bench scores ``QuadrotorTakeoverRule`` as that detector, on flights
whose outcome is known: it replays each flight's observations through the rule (as the person
would see them, one per control step) and reports

- **false alarms**: the share of flights that landed on which the rule would have taken over;
- **hits**: the share of failed flights on which it would have, and the median lead time
  (seconds from the first take-over to the episode's end).

Flyers: the scripted pilot (lands every time), the simulated person, and a worse one (0.6 s
delay, twice the hand noise), in gusts and in calm air, on seeds no other bench uses (20000+).
It compares the rule as configured with ``QuadrotorTakeoverConfig.instantaneous()``, the rule
before the gust calibration.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from col_core.cli import Opt, every, flat, parse
from col_core.envs.quadrotor import CONTROL_HZ, QuadrotorLandingEnv
from col_core.pilots import HumanConfig, QuadrotorPilot, QuadrotorTakeoverConfig, QuadrotorTakeoverRule, quadrotor_human

FLYERS = ("pilot", "person", "worse person")
SEED0 = 20_000


@dataclass(frozen=True)
class TakeoverBenchConfig:
    """Flights per (flyer, air) and where their seeds start."""

    episodes: int = 60
    """Flights per flyer and air (each flown once and judged by every rule)."""
    seed: int = SEED0
    """Env seed of the first flight (flight i: seed + i; the person's own noise: seed i)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError("episodes must be >= 1")


def _flyer(name: str, i: int):
    if name == "pilot":
        pilot = QuadrotorPilot()
        pilot.reset(i)
        return pilot.act
    config = HumanConfig() if name == "person" else HumanConfig(reaction_delay=0.6, noise_std=0.15)
    return quadrotor_human(seed=i, config=config).act


def fly(name: str, gusts: bool, episodes: int, seed: int = SEED0) -> list[tuple[np.ndarray, bool]]:
    """``episodes`` flights of one flyer: each one's observations (one row per control step) and
    whether it landed."""
    env = QuadrotorLandingEnv(gusts=gusts)
    flights = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        act, seen = _flyer(name, i), []
        while True:
            seen.append(np.asarray(obs, dtype=np.float32).copy())
            obs, _, terminated, truncated, info = env.step(act(obs))
            if terminated or truncated:
                break
        flights.append((np.stack(seen), bool(info["success"])))
    return flights


def first_takeover(rule: QuadrotorTakeoverRule, observations: np.ndarray) -> int | None:
    """The control step at which ``rule`` would take over a flight (None: never)."""
    rule.reset()
    for step, obs in enumerate(observations):
        if rule.in_danger(obs, step):
            return step
    return None


def score(config: QuadrotorTakeoverConfig, flights) -> dict:
    """False alarms on landed flights, hits and median lead time (s) on failed ones."""
    rule = QuadrotorTakeoverRule(config)
    landed = [first_takeover(rule, obs) is not None for obs, ok in flights if ok]
    leads = [(len(obs) - step) / CONTROL_HZ for obs, ok in flights if not ok
             for step in [first_takeover(rule, obs)] if step is not None]
    failed = sum(not ok for _, ok in flights)
    return {"landed": len(landed), "failed": failed,
            "false_alarm": float(np.mean(landed)) if landed else float("nan"),
            "hit": len(leads) / failed if failed else float("nan"),
            "lead_s": float(np.median(leads)) if leads else float("nan")}


RULES = {"perceived (default)": QuadrotorTakeoverConfig(), "instantaneous (before)": QuadrotorTakeoverConfig.instantaneous()}


def table(cfg: TakeoverBenchConfig) -> list[dict]:
    rows = []
    for gusts in (True, False):
        for name in FLYERS:
            flights = fly(name, gusts, cfg.episodes, cfg.seed)
            for rule_name, rule_cfg in RULES.items():
                rows.append({"air": "gusts" if gusts else "calm", "flyer": name, "rule": rule_name,
                             **score(rule_cfg, flights)})
    return rows


def render(rows: list[dict], command: str) -> str:
    def pct(x: float) -> str:
        return "  –  " if x != x else f"{100 * x:4.0f}%"

    lines = ["The simulated person's take-over rule as a failure detector (quadrotor landing)",
             f"  command: {command}",
             f"  {'air':<5} {'flyer':<12} {'rule':<22} {'landed':>6} {'failed':>6} {'false alarms':>12} {'hits':>6} {'lead':>6}"]
    for r in rows:
        lead = "  –" if r["lead_s"] != r["lead_s"] else f"{r['lead_s']:4.1f} s"
        lines.append(f"  {r['air']:<5} {r['flyer']:<12} {r['rule']:<22} {r['landed']:>6} {r['failed']:>6} "
                     f"{pct(r['false_alarm']):>12} {pct(r['hit']):>6} {lead:>6}")
    return "\n".join(lines)


@dataclass(frozen=True)
class TakeoverBench:
    """The take-over rule's false alarms and hits on flights of known outcome."""

    bench: Annotated[TakeoverBenchConfig, flat] = TakeoverBenchConfig()


def options(argv: list[str] | None = None) -> TakeoverBench:
    """``col bench takeover``'s command line (``--help``: the options; exit 2 on a bad one)."""
    return parse(TakeoverBench, argv, prog="col bench takeover",
                 shown={TakeoverBenchConfig: every(TakeoverBenchConfig, episodes=Opt())})


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.runner import command_line

    cfg = options(argv).bench
    t0 = time.perf_counter()
    print(render(table(cfg), command_line("takeover", argv)))
    print(f"  ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
