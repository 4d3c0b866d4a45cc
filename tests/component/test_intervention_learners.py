"""HG-DAgger and RLIF on the quadrotor with the simulated person watching (tiny budgets)."""

import numpy as np

from col_core.learn.bc import BC, BCConfig
from col_core.learn.col import CoL
from col_core.learn.demos import collect, with_history
from col_core.learn.interventions import Supervisor, TakeoverRelabel, run_hg_dagger
from col_core.learn.registry import algo_config, demonstrator, supervisor_person
from col_core.learn.run import _rewardless, make_envs
from col_core.learn.trainer import OffPolicyTrainer, TrainConfig

ENV = "col/QuadrotorLanding-v0"


def _setup(k: int = 1):
    import gymnasium as gym

    history, env, eval_env = make_envs(ENV, k)
    expert, _ = collect(gym.make(ENV), demonstrator(ENV, "clean", 4), 1, seed=3)
    return history, env, eval_env, with_history(expert, history)


def test_rlif_stores_only_takeover_rewards_and_the_persons_steps_as_expert_data():
    history, env, eval_env, expert = _setup()
    algo = CoL(history.feature_dim, 4, algo_config("rlpd", critic_ensemble=2, batch_size=16), seed=0)
    person = Supervisor(supervisor_person(ENV, 4, seed=1), history)
    config = TrainConfig(env_steps=400, learning_starts=10_000, eval_every=10_000, eval_episodes=1,
                         final_eval_episodes=1, seed=0)
    trainer = OffPolicyTrainer(env, eval_env, algo, config, expert=_rewardless(expert), intervener=person,
                               relabel=TakeoverRelabel())
    trainer.run()
    agent = trainer.agent_buffer.state_dict()
    expert_rows = trainer.expert_buffer.state_dict()
    assert person.takeovers > 0 and trainer.human_samples > 0  # the untrained agent needed help
    assert set(np.unique(agent["reward"])) <= {0.0, -1.0}
    assert (expert_rows["reward"] == 0).all()  # the demos and the person's steps carry no reward
    # one -1 per take-over that followed an agent step (a take-over at an episode's first step has none)
    assert 1 <= int((agent["reward"] == -1).sum()) <= person.takeovers
    # every flown step was stored once (the held-back agent step is flushed at each episode end)
    assert len(agent["reward"]) == len(expert) + 400
    assert len(expert_rows["reward"]) == len(expert) + trainer.human_samples


def test_hg_dagger_adds_the_persons_steps_and_refits():
    history, env, eval_env, expert = _setup()
    bc = BC(history.feature_dim, 4, BCConfig(**{**BCConfig.baseline().__dict__, "epochs": 2}), seed=0)
    person = Supervisor(supervisor_person(ENV, 4, seed=1), history)
    rows = []
    final = run_hg_dagger(env, eval_env, bc, person, expert,
                          TrainConfig(env_steps=300, eval_every=150, eval_episodes=1, final_eval_episodes=2),
                          log=rows.append)
    phases = [r["phase"] for r in rows]
    assert phases[0] == "after_pretraining" and phases[-1] == "final" and "training" in phases
    assert final["env_steps"] == 300 and final["human_samples"] > 0 and person.takeovers > 0
    # each refit is 2 epochs over the demos plus everything the person flew so far: more updates
    # than fitting the demos alone
    per_fit = -(-len(expert) // 64) * 2
    assert final["updates"] > per_fit
