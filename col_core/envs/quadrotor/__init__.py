"""The MuJoCo quadrotor landing task (SPEC §3)."""

from col_core.envs.quadrotor.landing import QuadrotorLandingConfig, QuadrotorLandingEnv

__all__ = ["QuadrotorLandingConfig", "QuadrotorLandingEnv"]
