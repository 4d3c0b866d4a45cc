"""The MuJoCo quadrotor landing task (SPEC §3)."""

from col_core.envs.quadrotor.landing import (
    ACT_DIM,
    CONTROL_HZ,
    OBS_DIM,
    QuadrotorLandingConfig,
    QuadrotorLandingEnv,
)

__all__ = ["ACT_DIM", "CONTROL_HZ", "OBS_DIM", "QuadrotorLandingConfig", "QuadrotorLandingEnv"]
