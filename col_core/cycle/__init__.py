"""The Cycle-of-Learning with demonstrations and interventions, run offline with simulated people.

This is the seed's AAAI-19 chapter, "Combining Learning from Human Demonstrations and
Interventions" (SPEC §2): a BC policy ``pi`` (``BCConfig.realtime()``: MLP 130-72-40, RMSProp
1e-4) starts from random weights; a participant either demonstrates (flies whole episodes) or
supervises the agent and intervenes (takes over, corrects, hands back). Only human-controlled
steps are stored in the human dataset ``D_H`` and counted as human samples (the seed's count,
and the reason interventions need fewer samples). A model is saved after every episode.

Choices where the seed is vague or where offline use differs from the seed:

- **When the policy is updated.** The seed's *Update Policy* procedure is a separate thread that
  watches the size of ``D_H`` and, on new samples, trains on minibatches of 64 until the loss
  is below 0.005 or 2000 updates have run, concurrently with the control loop. Offline there is
  no wall clock to race, so we update at the end of every human segment instead
  (``update_rule="segment"``): when the person hands control back during an intervention, and
  at the end of every episode, provided ``D_H`` has grown since the last update. The update
  takes effect from the next control step on, as the thread's would after its first minibatch.
  ``update_rule="episode"`` updates only at episode ends (a slower thread).
- **Observation scaling.** The network scales its inputs by a fixed mean and std
  (``networks.py``). We take them from every observation seen in the session up to the first
  update (agent- and human-flown steps alike: what the sensors showed, not human samples) and
  never change them afterwards, so every saved model is self-contained. In a demonstration
  session this is the first demonstration; in an intervention session, the first episode up
  to the end of the first human segment. Before that the random policy sees raw inputs.
- **Gusts.** On by default (SPEC §3's task). The seed's demonstrations + interventions study
  predates its gust model, which arrives with the later CoL chapter ("a modified version of the
  environment ... in a simulated gusty environment"); ``gusts=False`` is that study's calm air.
- **Seeds.** Episode ``i`` of a session starts from env seed ``env_seed_offset + i``; the
  simulated person's noise and the policy's initial weights are derived from the participant
  and these seeds, so a session is a deterministic function of its config.

The last two modalities (learning from evaluation, then RL: SPEC §1) are run by the CoL
actor-critic, not by the BC session: ``run_full_cycle`` chains demonstrations -> interventions
(``run_session``) -> evaluations (the agent flies, ``SimulatedEvaluator`` presses good / bad,
the human reward model R_H is refitted) -> RL (rewards from R_H), and measures the success rate
after each stage. ``AdvantageSwitching`` is SPEC §1 (c). Design and measurements:
docs/learning.md, "Evaluations, the human reward model and RL".

Where things live (every name is also importable from ``col_core.cycle`` itself):

- ``modality.py``: ``Modality``, the conditions and ``schedule``, the cycle's order
  ``PROGRESSION``, ``EpisodeOutcome`` (what a switching function sees of an episode);
- ``switching.py``: the ``SwitchingFunction`` protocol and the manual, budget, performance and
  advantage switching functions, ``make_switching``, ``critic_advantage``;
- ``session.py``: the demonstrations + interventions BC session (``run_session``) and
  ``evaluate_model``;
- ``protocol.py``: the seed's protocol over simulated participants (``run_protocol``; its
  tables are ``col_core.bench.protocol``);
- ``actor_critic.py``: the one actor-critic of the last two stages (``ActorCritic``,
  ``ActorCriticConfig``, ``cycle_col``, ``intervention_rewards``) and the live sim's
  ``VersionSelection``, shared by the offline cycle and the live worker (``app/actor_critic.py``
  keeps only the adapter from store rows);
- ``full.py``: the full cycle (``run_full_cycle``, ``run_full_cycles``).

Pools of worker processes and mean ± s.e. come from ``col_core.bench.runner``.
"""

from __future__ import annotations


from col_core.bench.runner import mean_se
from col_core.cycle import actor_critic, full, modality, protocol, session, switching
from col_core.cycle.actor_critic import (
    ActorCritic,
    ActorCriticConfig,
    VersionSelection,
    cycle_col,
    intervention_rewards,
)
from col_core.cycle.full import (
    FullCycleConfig,
    FullCycleResult,
    StageResult,
    _ActorCritic,
    _actor_critic,
    _fly,
    _full_cycle_job,
    _human_stages,
    _intervention_states,
    _label_stats,
    _learn_from_episode,
    _load_session,
    _stage,
    _success,
    full_cycle_summary,
    run_full_cycle,
    run_full_cycles,
)
from col_core.cycle.modality import (
    CONDITIONS,
    FULL_PROGRESSION,
    PROGRESSION,
    UPDATE_RULES,
    EpisodeOutcome,
    Modality,
    _next,
    _streak,
    schedule,
)
from col_core.cycle.protocol import ProtocolRow, _protocol_configs, _protocol_job, _row, run_protocol
from col_core.cycle.session import (
    ACT_DIM,
    EVAL_SEED,
    OBS_DIM,
    EpisodeRecord,
    SessionConfig,
    SessionResult,
    _control,
    _episode,
    _new_session,
    _save,
    _seed,
    _Session,
    _trajectory,
    evaluate_model,
    load_policy,
    quadrotor_human,
    run_session,
)
from col_core.cycle.switching import (
    SWITCHING,
    AdvantageSwitching,
    BudgetSwitching,
    ManualSwitching,
    PerformanceSwitching,
    SwitchingFunction,
    critic_advantage,
    make_switching,
)
