"""A run's human time from its stored episodes and labels: ``HumanTimeMixin`` of ``Store``.

The rules are ``col_core.learn.human_time``'s (flying, watching by modality, labeling by label
source); this module only reads the rows they need. Episodes count once they have ended (an open
episode's ``n_steps`` is filled at its end); aborted and interrupted ones count too (the person
spent that time), but only an episode that ended on its own and that the agent flew alone
(no human step) is a point of the success curve.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select

from col_core.learn.human_time import CurvePoint, Event, HumanTime, charges_clip, episode_time, label_time, success_curve
from col_core.vocab import Modality, Outcome, values

from app.store.models import Episode, Label

#: Outcomes of an episode that ran to its end (its success measures the policy that flew it).
_FINISHED = {Outcome.LANDED.value, Outcome.MISSED.value, Outcome.TIMEOUT.value}


@dataclass(frozen=True)
class StageHumanTime:
    """One modality's (stage's) ended episodes and the human time they cost (their labels' too:
    a label counts in the stage of the episode it labels)."""

    mode: str
    episodes: int
    time: HumanTime


@dataclass(frozen=True)
class RunHumanTime:
    """A run's human time per stage, in total, and the success curve over it."""

    run_id: int
    control_hz: float
    stages: tuple[StageHumanTime, ...]
    """The modalities the run has ended episodes in, in the vocabulary's order."""
    total: HumanTime
    curve: tuple[CurvePoint, ...]
    """Success rate of the newest agent-only episodes against cumulative human minutes."""


class HumanTimeMixin:
    """``Store``'s human-time query (its ``_read`` sessions)."""

    def human_time(self, run_id: int, *, control_hz: float) -> RunHumanTime:
        """Flying, watching and labeling seconds of a run per stage, and success vs human minutes."""
        with self._read() as s:
            eps = s.execute(select(Episode.id, Episode.mode, Episode.n_steps, Episode.human_steps,
                                   Episode.ended_at, Episode.outcome, Episode.success)
                            .where(Episode.run_id == run_id, Episode.ended_at.is_not(None))).all()
            labels = s.execute(select(Label.episode_id, Label.user_id, Label.source, Label.created_at)
                               .join(Episode, Label.episode_id == Episode.id)
                               .where(Episode.run_id == run_id, Episode.ended_at.is_not(None))
                               .order_by(Label.created_at, Label.id)).all()
        per_mode: dict[str, list] = {}
        events, by_id = [], {e.id: e for e in eps}
        for e in eps:
            cost = episode_time(e.mode, e.n_steps, e.human_steps, control_hz)
            per_mode.setdefault(e.mode, [0, HumanTime()])
            per_mode[e.mode][0] += 1
            per_mode[e.mode][1] += cost
            alone = e.human_steps == 0 and e.outcome in _FINISHED and e.success is not None
            events.append(Event(e.ended_at, cost, bool(e.success) if alone else None))
        charged: set[tuple[int, int | None]] = set()
        for lab in labels:  # one clip per labeler and episode, at their first label of it
            key = (lab.episode_id, lab.user_id)
            if not charges_clip(lab.source) or key in charged:
                continue
            charged.add(key)
            ep = by_id[lab.episode_id]
            cost = label_time(lab.source, ep.n_steps, control_hz)
            per_mode[ep.mode][1] += cost
            events.append(Event(lab.created_at, cost))
        order = {m: i for i, m in enumerate(values(Modality))}
        stages = tuple(StageHumanTime(m, n, t) for m, (n, t) in sorted(per_mode.items(), key=lambda kv: order.get(kv[0], 99)))
        total = sum((st.time for st in stages), HumanTime())
        return RunHumanTime(run_id, float(control_hz), stages, total, tuple(success_curve(events)))
