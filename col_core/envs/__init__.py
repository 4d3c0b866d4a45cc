"""Registration of every ``col/...`` environment id with gymnasium."""

import gymnasium as gym

_QUAD = "col_core.envs.quadrotor.landing:QuadrotorLandingEnv"

ENV_IDS = (
    "col/QuadrotorLanding-v0",
    "col/QuadrotorLanding3Action-v0",
    "col/QuadrotorLanding2Action-v0",
    "col/LunarLanderContinuousSparse-v0",
    "col/QuadrotorAvoidance-v0",
    "col/PendulumHeavy-v0",
    "col/PendulumLong-v0",
    "col/PendulumLowGravity-v0",
    "col/TargetTracking-v0",
    "col/TargetTrackingLinear-v0",
    "col/TargetTrackingRandom-v0",
    "col/MorphingWing-v0",
)


def _register() -> None:
    if ENV_IDS[0] in gym.registry:
        return
    # The 500-step limit is part of the task (the reward is paid at the last step), so the env
    # enforces it itself; no TimeLimit wrapper is added.
    gym.register(ENV_IDS[0], entry_point=_QUAD, kwargs={"n_actions": 4})
    gym.register(ENV_IDS[1], entry_point=_QUAD, kwargs={"n_actions": 3})
    gym.register(ENV_IDS[2], entry_point=_QUAD, kwargs={"n_actions": 2})
    gym.register(ENV_IDS[3], entry_point="col_core.envs.lunar:make_sparse_lunar")
    # CyberSteer's task (SPEC §6); its time limit is part of the env, like the landing task's.
    gym.register(ENV_IDS[4], entry_point="col_core.envs.quadrotor.avoidance:QuadrotorAvoidanceEnv")
    # The seed's DDPG validation pendulums (SPEC §8): Pendulum-v1 with one parameter changed.
    from col_core.envs.pendulum import MAX_EPISODE_STEPS, VARIANTS

    for env_id, params in VARIANTS.items():
        gym.register(env_id, entry_point="col_core.envs.pendulum:PendulumVariantEnv", kwargs=params,
                     max_episode_steps=MAX_EPISODE_STEPS)
    # The strap-down camera's ground-target tracking (SPEC §8); the simulated minute is the env's own.
    for env_id, motion in zip(ENV_IDS[8:11], ("static", "linear", "random")):
        gym.register(env_id, entry_point="col_core.envs.tracking:TargetTrackingEnv", kwargs={"motion": motion})
    # The morphing wing's SMA plant (SPEC §8); its 200-step episode is the env's own.
    gym.register(ENV_IDS[11], entry_point="col_core.envs.morphing:MorphingWingEnv")


_register()
