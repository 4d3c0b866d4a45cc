"""What the HUD shows of a ``SimLoop``: its ``state`` message, its ``stats`` and the summary of an
ended episode (the loop thread publishes a ``snapshot`` after every tick; any thread reads them)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.sim.recorder import Episode
from app.sim.timing import quantile

if TYPE_CHECKING:
    from app.sim.loop import SimLoop


def episode_summary(ep: Episode, outcome: str, success: bool | None, distance_m: float) -> dict:
    """An ended episode as the HUD's ``last_episode``: its index and id, mode, outcome, success,
    return, steps (all and the person's) and the horizontal distance from the pad's centre."""
    return {"episode": ep.index, "episode_id": ep.ref.id, "mode": ep.mode.value, "outcome": outcome,
            "success": success, "return": round(float(ep.ret), 4), "steps": ep.steps,
            "human_steps": ep.human_steps, "distance_m": round(float(distance_m), 2)}


def snapshot(ep: Episode | None, obs, position, controller, sample, fresh, help_requested: bool) -> dict:
    """What the loop thread publishes after a tick: who flew it, the pad (from ``obs``), the
    drone's ``position`` and the person's input (``sample``, ``fresh``)."""
    return {
        "controller": controller,
        "episode": ep.index if ep else None,
        "step": ep.steps if ep else 0,
        "pad": [float(obs[12]), float(obs[13]), float(obs[14])],
        "position": position.round(3).tolist(),
        "input_fresh": bool(fresh),
        "input_source": sample.source if sample is not None else None,
        "takeover": bool(fresh and sample.takeover),
        "help_requested": help_requested,
    }


def state(sim: SimLoop) -> dict:
    """The HUD's ``state`` message: modality, run, episode, policy, input and store figures."""
    snap = sim.snapshot()
    ep = sim.episode
    rejected = sim.watcher.rejected  # a version refused for its history (it does not fly)
    return {
        "type": "state",
        "mode": sim.mode.value,
        "switching": sim.switching.kind,
        "controller": snap.get("controller", "agent"),
        "paused": sim.paused,
        "run_id": sim.run_id,
        "episode": ep.index if ep else snap.get("episode"),
        "episode_id": ep.ref.id if ep else None,
        "step": ep.steps if ep else 0,
        "policy_version": sim.policy_version,
        "policy_latency_s": sim.policy_latency_s,
        # how long the flying version has flown: a latency is news only just after it arrived
        "policy_age_s": sim.policy_age_s(),
        "history": sim.run_history.k,
        "policy_history": sim.run_history.k,  # a version of another k is never flown
        "policy_error": rejected["error"] if rejected else None,
        "policy_rejected_version": rejected["version"] if rejected else None,
        "recent_successes": list(sim.recent),
        "last_outcome": sim.last_outcome,
        "input_fresh": snap.get("input_fresh", False),
        "input_source": snap.get("input_source"),
        "takeover": snap.get("takeover", False),
        # requested interventions: the agent asks the person to take over (the HUD's prompt)
        "help_requested": snap.get("help_requested", False),
        "request_rate": sim.requests.rate,
        "uncertainty": sim.requests.uncertainty,
        "requests": sim.requests.episode_requests,
        "input_rate_hz": sim.control.rate_hz(),
        "pad": snap.get("pad", [-1.0, -1.0, 0.0]),
        "position": snap.get("position", [0.0, 0.0, 0.0]),
        "rtf": sim.timer.rtf(),
        "dropped_writes": sim.writer.dropped,  # recorded data the store never got
        "store_queue": sim.writer.pending,  # writes queued for the store, not yet committed
        # a demonstration that waits for the person's first move (nothing is recorded yet)
        "waiting_for_person": bool(ep is not None and ep.waiting),
        "stalled_steps": ep.stalled_steps if ep else 0,
        "human_steps": ep.human_steps if ep else 0,  # a flown episode: the page asks before aborting it
        "last_episode": None if sim.last_episode is None else {**sim.last_episode[1],
                                                               "episode_id": sim.last_episode[0].id},
    }


def stats(sim: SimLoop) -> dict:
    """Pacing (``LoopTimer.stats``), input and policy latencies, store errors, the first motion."""
    return {
        **sim.timer.stats(),
        "input_latency_median_s": quantile(sim.input_latency, 0.5),
        "input_latency_p99_s": quantile(sim.input_latency, 0.99),
        "policy_latency_median_s": quantile(sim.latencies, 0.5),
        "rtf": sim.timer.rtf(),
        "store_errors": sim.writer.errors,
        "dropped_writes": sim.writer.dropped,
        # the last demonstration's first step, wall times (s): its input arrived, the step
        # began; the viewer stamps when it sent that step's first pose (``traced_push_time``)
        "first_motion": sim.first_motion,
    }
