"""``col bench requests``: the agent asks for help vs the person noticing (gusty quadrotor).

Per simulated participant (one seed each), the same budget of episodes, a BC ensemble from
random weights (``BCConfig.realtime`` with ``--ensemble`` members and at most ``--max-updates``
minibatches per update, the per-episode update rule, so it runs on two cores):

1. **How well uncertainty predicts take-overs (AUC).** The policy after the ``--demos``
   demonstrations flies ``--auc-episodes`` intervention episodes, frozen, the person watching;
   at every agent-flown step each estimator of ``col_core.learn.uncertainty`` is recorded
   (``ensemble``: the members' disagreement; ``critic``: the spread of a critic ensemble fitted
   to the demonstrations by fitted Q evaluation of this policy; ``sensitivity``; ``novelty``:
   the distance to the nearest demonstrated state; ``classifier``: a learned "will need help"
   probability), labelled by whether the person takes over within ``--horizon`` steps. The
   classifier is fitted on the first half of the episodes; every estimator's AUC is taken on the
   second half (held out).
2. **Requests vs person-gated interventions.** ``--demos`` demonstrations then
   ``--interventions`` episodes in one of three conditions: ``person`` (Intervention: the
   person takes over when they see danger), ``requests`` (Requested intervention: the agent
   also asks at ``--rate`` of its steps, the person still takes over unasked) and
   ``requests-only`` (the person takes over only when asked). Reported: the person's take-over
   steps over the intervention episodes, take-overs, requests, and the final policy's success
   on ``--eval`` gusty episodes (the same for every condition).

Every figure is mean ± s.e. over participants.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated

import numpy as np
import torch

from col_core.cli import Opt, every, flat, parse
from col_core.cycle.session import EVAL_SEED, SessionConfig, evaluate_model, load_policy, run_session
from col_core.envs.quadrotor import ACT_DIM, QuadrotorLandingEnv
from col_core.learn.bc import BCConfig
from col_core.learn.checkpoint import history_of
from col_core.learn.history import CurrentObservation
from col_core.learn.networks import CriticEnsemble
from col_core.learn.uncertainty import (
    ESTIMATORS,
    REQUEST_ESTIMATORS,
    action_disagreement,
    HelpClassifier,
    critic_disagreement,
    novelty,
    rank_auc,
    sensitivity,
    takeover_ahead,
)
from col_core.pilots import HumanConfig, quadrotor_human
from col_core.vocab import Modality

CONDITIONS = ("person", "requests", "requests-only")
AUC_SEED = 500_000
"""The frozen policy's AUC episodes are reset from this seed on (apart from training and evaluation)."""


@dataclasses.dataclass(frozen=True)
class Budget:
    """One participant's budget (module docstring: what each part measures)."""

    demos: int = 2
    """Demonstrations before the intervention episodes (and before the AUC episodes)."""
    interventions: int = 4
    """Intervention episodes of each condition."""
    eval_episodes: int = 20
    """Gusty episodes the final policy's success is measured on."""
    auc_episodes: int = 4
    """Frozen-policy episodes the estimators' AUC is measured on (the classifier is fitted on the
    first half, every AUC taken on the second)."""
    horizon: int = 10
    """A step counts as "needs help" when the person takes over within this many steps."""
    rate: float = 0.05
    """Target request rate in (0, 1): the share of agent steps on which the agent asks."""
    ensemble: int = 3
    """Members of the BC ensemble (at least 2: their disagreement is an estimator)."""
    max_updates: int = 300
    """At most this many minibatches per BC update."""
    critic_updates: int = 300
    """Updates of the critic ensemble's fitted Q evaluation."""
    estimator: str = "auto"
    """The uncertainty the request rule reads (``policy_uncertainty``; "auto": the ensemble's
    disagreement; "classifier": "will need help" fitted on the person's unasked take-overs, from
    the first)."""

    def __post_init__(self) -> None:
        if self.auc_episodes < 2:
            raise ValueError("--auc-episodes must be >= 2 (the classifier is fitted on the first half)")
        if min(self.demos, self.interventions, self.eval_episodes, self.horizon, self.max_updates,
               self.critic_updates) < 1 or self.ensemble < 2:
            raise ValueError("counts must be >= 1 and --ensemble >= 2")
        if not 0.0 < self.rate < 1.0:
            raise ValueError("--rate must be in (0, 1)")
        if self.estimator not in REQUEST_ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r}; known: {', '.join(REQUEST_ESTIMATORS)}")


def _session_config(b: Budget, participant: int, condition: str) -> SessionConfig:
    bc = dataclasses.replace(BCConfig.realtime(), ensemble=b.ensemble, max_updates=b.max_updates)
    human = HumanConfig(watches=condition != "requests-only")
    return SessionConfig(episodes=b.demos + b.interventions, participant=participant, bc=bc,
                         update_rule="episode", request_rate=b.rate, human=human,
                         request_estimator=b.estimator)


def _modalities(b: Budget, condition: str) -> list[Modality]:
    later = Modality.INTERVENTION if condition == "person" else Modality.REQUESTED_INTERVENTION
    return [Modality.DEMONSTRATION] * b.demos + [later] * b.interventions


def fit_critic(trajectory, actor, members: int = 5, updates: int = 300, gamma: float = 0.99,
               seed: int = 0) -> CriticEnsemble:
    """A critic ensemble of ``actor`` fitted to ``trajectory``'s transitions by fitted Q
    evaluation (TD targets ``r + gamma (1 - done) Q'(s', pi(s'))``, Polyak targets); each member
    its own initialisation and minibatches."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    o, a, r, o2, d = (torch.as_tensor(np.asarray(x, np.float32)) for x in
                      (trajectory.obs, trajectory.action, trajectory.reward, trajectory.next_obs, trajectory.done))
    critic = CriticEnsemble(o.shape[1], a.shape[1], hidden=(64, 64), n=members)
    std = o.std(0)
    critic.set_obs_scaling(o.mean(0), std)
    target = CriticEnsemble(o.shape[1], a.shape[1], hidden=(64, 64), n=members)
    target.load_state_dict(critic.state_dict())
    opt = torch.optim.Adam(critic.parameters(), lr=1e-3)
    with torch.no_grad():
        a2 = actor(o2)
    for _ in range(updates):
        idx = torch.as_tensor(rng.integers(0, len(o), size=(members, min(128, len(o)))))
        with torch.no_grad():
            y = r[idx] + gamma * (1 - d[idx]) * torch.stack(
                [m(o2[i], a2[i]) for m, i in zip(target.members, idx)])
        q = torch.stack([m(o[i], a[i]) for m, i in zip(critic.members, idx)])
        loss = ((q - y) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with torch.no_grad():
            for p, tp in zip(critic.parameters(), target.parameters()):
                tp.mul_(0.95).add_(0.05 * p)
    return critic


def auc_run(b: Budget, participant: int, session) -> dict:
    """AUC of each estimator for one participant's policy after the demonstrations."""
    state = session.models[b.demos - 1]
    history = history_of(state)
    bc = load_policy(state)
    demo = session.trajectory
    keep = demo.episode < b.demos
    demo_t = dataclasses.replace(demo, **{f.name: getattr(demo, f.name)[keep] for f in dataclasses.fields(demo)
                                          if isinstance(getattr(demo, f.name), np.ndarray)})
    critic = fit_critic(demo_t, bc.actor, updates=b.critic_updates, seed=participant)
    env = history.wrap(QuadrotorLandingEnv(gusts=True, n_actions=ACT_DIM))
    human = CurrentObservation(quadrotor_human(n_actions=ACT_DIM, seed=participant), history)
    scale = bc.actor.members[0].obs_std.numpy()
    scores = {k: [] for k in ESTIMATORS}
    flags, episodes, states = [], [], []
    for e in range(b.auc_episodes):
        seed = AUC_SEED + 1000 * participant + e
        human.reset(seed)
        obs, _ = env.reset(seed=seed)
        while True:
            scores["ensemble"].append(float(action_disagreement(bc.actor, obs)[0]))
            scores["critic"].append(float(critic_disagreement(critic, bc.actor, obs)[0]))
            scores["sensitivity"].append(float(sensitivity(bc.actor, obs)[0]))
            scores["novelty"].append(float(novelty(demo_t.obs[demo_t.human], obs, scale)[0]))
            action, in_control = human.supervise(obs, bc.act(obs))
            flags.append(in_control)
            states.append(np.asarray(obs, np.float32))
            episodes.append(e)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    label, scored = takeover_ahead(flags, episodes, b.horizon)
    states, episodes = np.stack(states), np.asarray(episodes)
    train = scored & (episodes < b.auc_episodes // 2)
    test = scored & (episodes >= b.auc_episodes // 2)
    clf = HelpClassifier(states.shape[1], seed=participant).fit(states[train], label[train])
    scores["classifier"] = clf(states).numpy()
    out = {k: rank_auc(np.asarray(v)[test], label[test]) for k, v in scores.items()}
    out["positives"] = int(label[test].sum())
    out["scored"] = int(test.sum())
    return out


def condition_run(b: Budget, participant: int, condition: str):
    """One participant's session in one condition: (the session, its row of figures)."""
    s = run_session(_session_config(b, participant, condition), _modalities(b, condition))
    later = s.records[b.demos:]
    ev = evaluate_model(s.final_model, episodes=b.eval_episodes, seed=EVAL_SEED, gusts=True)
    row = {"takeover_steps": sum(r.human_steps for r in later), "takeovers": sum(r.takeovers for r in later),
           "requests": sum(r.requests for r in later), "answered": sum(r.requested_takeovers for r in later),
           "agent_steps": sum(r.steps - r.human_steps for r in later),
           "train_success": float(np.mean([r.success for r in later])), "final_success": ev["success_rate"]}
    return s, row


def run(b: Budget, participants: list[int], conditions=CONDITIONS, log=print, auc_only: bool = False) -> dict:
    aucs, rows = [], {c: [] for c in conditions}
    for p in participants:
        if auc_only:  # the demonstrations alone, then the frozen policy's AUC episodes
            cfg = dataclasses.replace(_session_config(b, p, "person"), episodes=b.demos)
            aucs.append(auc_run(b, p, run_session(cfg, [Modality.DEMONSTRATION] * b.demos)))
            log(f"  participant {p} AUC " + " ".join(f"{k}={v:.3g}" for k, v in aucs[-1].items()))
            continue
        for c in conditions:
            s, row = condition_run(b, p, c)
            rows[c].append(row)
            log(f"  participant {p} {c:<13} " + " ".join(f"{k}={v:.3g}" for k, v in row.items()))
            if c == conditions[0]:
                aucs.append(auc_run(b, p, s))
                log(f"  participant {p} AUC " + " ".join(f"{k}={v:.3g}" for k, v in aucs[-1].items()))
    return {"auc": aucs, "rows": rows}


def report(result: dict, b: Budget, command: str) -> str:
    from col_core.bench.runner import mean_se

    def ms(values, fmt="{:.3f}"):
        m, se = mean_se(values)
        return f"{fmt.format(m)} ± {fmt.format(se)}"

    n = len(result["auc"])
    budget = (f"{b.demos} demonstrations" if not any(result["rows"].values())
              else f"{b.demos} demonstrations + {b.interventions} intervention episodes")
    lines = [f"col bench requests  (command: {command})",
             f"  {n} participants, gusts; {budget}, BC ensemble of {b.ensemble} (<= {b.max_updates} minibatches per update), request rate {b.rate} "
             f"on the {b.estimator} uncertainty, final success on {b.eval_episodes} episodes",
             f"  AUC of take-over within {b.horizon} steps ({b.auc_episodes} frozen-policy episodes each, "
             f"the last {b.auc_episodes - b.auc_episodes // 2} held out; 0.5 = chance):"]
    for k in ESTIMATORS:
        vals = [a[k] for a in result["auc"] if np.isfinite(a[k])]
        lines.append(f"    {k:<12} {ms(vals) if vals else 'n/a'}  ({len(vals)} participants with take-overs)")
    if not any(result["rows"].values()):
        return "\n".join(lines)
    lines.append("  condition       take-over steps   take-overs     requests   training-episode success  final success")
    for c, rows in result["rows"].items():
        lines.append(f"    {c:<13} {ms([r['takeover_steps'] for r in rows], '{:.1f}'):>16} "
                     f"{ms([r['takeovers'] for r in rows], '{:.1f}'):>13} {ms([r['requests'] for r in rows], '{:.1f}'):>13} "
                     f"{ms([r['train_success'] for r in rows], '{:.2f}'):>20} {ms([r['final_success'] for r in rows], '{:.2f}'):>18}")
    return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class RequestsBench:
    """The agent asks for help vs the person noticing, over simulated participants."""

    budget: Annotated[Budget, flat] = Budget()
    participants: int = 3
    """Simulated participants (one seed each)."""
    first_participant: int = 0
    """Seed of the first participant (then +1 each)."""
    conditions: tuple[str, ...] = CONDITIONS
    """Who takes over when (module docstring)."""
    auc_only: bool = False
    """Only the AUC of the estimators (no conditions)."""

    def __post_init__(self) -> None:
        if self.participants < 1:
            raise ValueError("--participants must be >= 1")
        if not self.conditions:
            raise ValueError("--conditions needs at least one condition")


def options(argv: list[str] | None = None) -> RequestsBench:
    """``col bench requests``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(RequestsBench, argv, prog="col bench requests", description=__doc__.splitlines()[0],
                 shown={Budget: every(Budget, eval_episodes=Opt(name="eval"),
                                      estimator=Opt(choices=tuple(REQUEST_ESTIMATORS))),
                        RequestsBench: every(RequestsBench, conditions=Opt(choices=CONDITIONS))})


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.runner import command_line

    a = options(argv)
    torch.set_num_threads(1)
    b = a.budget
    people = list(range(a.first_participant, a.first_participant + a.participants))
    result = run(b, people, () if a.auc_only else tuple(a.conditions), log=lambda s: print(s, flush=True),
                 auc_only=a.auc_only)
    print(report(result, b, command_line("requests", argv)))
    return 0
