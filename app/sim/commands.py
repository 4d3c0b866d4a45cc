"""What other threads ask of the sim: one frozen dataclass per command.

HTTP routes run on other threads than the loop, which owns the env and the episode. They never
touch either: ``SimLoop.submit`` queues a command and the loop runs it between two steps, so a
command never lands in the middle of one. ``from_name`` builds a command from the routes' words
(``SimLoop.command("mode", "rl")``), refusing an unknown name or modality before anything is
queued.
"""

from __future__ import annotations

from dataclasses import dataclass

from col_core.cycle import Modality

MODES = tuple(Modality)


@dataclass(frozen=True)
class Pause:
    """Stop stepping; the episode stays open."""


@dataclass(frozen=True)
class Resume:
    """Step again from now (no catching up on the paused time)."""


@dataclass(frozen=True)
class Reset:
    """End the episode as "aborted"; the next one starts at once."""


@dataclass(frozen=True)
class SetMode:
    """Change the modality by hand: an episode has one modality, so a change cuts it."""

    mode: Modality


@dataclass(frozen=True)
class SetSwitching:
    """Choose the switching function by its name (``make_switching``'s kinds, or "advantage")."""

    kind: str


@dataclass(frozen=True)
class NewRun:
    """Start a new run from an untrained policy (``name`` None: one from the time)."""

    name: str | None = None


@dataclass(frozen=True)
class SetRequestRate:
    """The target share of agent steps on which the agent asks for help (requested interventions)."""

    rate: float

    def __post_init__(self) -> None:
        if not (isinstance(self.rate, (int, float)) and 0.0 < float(self.rate) < 1.0):
            raise ValueError("request rate must be a number in (0, 1)")


@dataclass(frozen=True)
class LiveLabel:
    """A live good / bad press (not ``Label``: that is the vocabulary's enum of its values)."""

    label: str
    client_id: str | None = None
    user_id: int | None = None


Command = Pause | Resume | Reset | SetMode | SetSwitching | NewRun | SetRequestRate | LiveLabel

_BY_NAME = {"pause": Pause, "resume": Resume, "reset": Reset, "new_run": NewRun, "mode": SetMode,
            "switching": SetSwitching, "label": LiveLabel, "request_rate": SetRequestRate}


def from_name(name: str, value=None) -> Command:
    """The command a route names: ``value`` is the mode's or switching's name, the new run's name,
    or a label's fields (a dict); ignored by pause, resume and reset."""
    kind = _BY_NAME.get(name)
    if kind is None:
        raise ValueError(f"unknown command {name!r}")
    if kind is SetMode:
        if value not in {m.value for m in MODES}:
            raise ValueError(f"mode must be one of {[m.value for m in MODES]}")
        return SetMode(Modality(value))
    if kind is LiveLabel:
        return LiveLabel(**value)
    if kind in (Pause, Resume, Reset):
        return kind()
    return kind(value)
