"""A search space over one training run's config dataclasses (what ``col sweep`` samples).

A parameter is ``NAME=SPEC``. ``NAME`` is a field of one of the run's configs:

- ``run.FIELD``: ``learn.run.RunConfig`` (``run.env_id``, ``run.algo``, ``run.demos``, ``run.history`` ...);
- ``train.FIELD``: ``learn.trainer.TrainConfig`` (``train.env_steps``, ``train.eval_every`` ...);
- ``algo.FIELD[.SUB]``: the algorithm's config (``CoLConfig``, ``DDPGConfig``, BC's
  ``BCConfig.baseline()``), nested dataclasses by dots (``algo.weights.bc``); it becomes the
  run's ``algo_overrides``.

``SPEC`` is a distribution or a plain value (fixed in every trial):

| spec                    | fields      | samples                                  |
|-------------------------|-------------|------------------------------------------|
| ``uniform:A:B``         | float       | uniform in [A, B]                        |
| ``loguniform:A:B``      | float       | log-uniform in [A, B] (0 < A < B)        |
| ``int:A:B``             | int         | an integer in [A, B], both included      |
| ``logint:A:B``          | int         | log-uniform integer in [A, B]            |
| ``choice:V1,V2,...``    | any         | one of the values                        |
| ``grid:V1,V2,...``      | any         | every value (one trial per value and sample) |
| ``V``                   | any         | V                                        |

Values are parsed by the field's type (``none`` for an optional field; a tuple of ints as
``128x128``). From YAML a list is a ``choice`` and a number a plain value. Every name, type
and value is checked before a trial starts, against the dataclasses themselves (their
``__post_init__`` validation included): a typo gets the closest field names in its error.
"""

from __future__ import annotations

import difflib
import math
import types
import typing
from dataclasses import dataclass, fields, is_dataclass, replace

from col_core.learn.bc import BCConfig
from col_core.learn.registry import ALGORITHMS, algo_config
from col_core.learn.run import RunConfig
from col_core.learn.trainer import TrainConfig

KINDS = ("fixed", "uniform", "loguniform", "int", "logint", "choice", "grid")
NAMESPACES = ("run", "train", "algo")
_RUN_SKIP = ("train", "algo_overrides")  # set through train.* and algo.*


class SpaceError(ValueError):
    """A parameter that names no field, has the wrong type or a value its config refuses."""


@dataclass(frozen=True)
class Param:
    """One dimension of the space: a config field and how trials choose its value."""

    name: str
    """``run.X``, ``train.X`` or ``algo.X[.Y]``."""
    kind: str
    """One of ``KINDS``."""
    values: tuple
    """(value,) for fixed; (low, high) for ranges (the values checked against the configs);
    the values of choice / grid."""


def _field_type(cls, name: str):
    hints = typing.get_type_hints(cls)
    if name not in hints or name not in {f.name for f in fields(cls)}:
        names = [f.name for f in fields(cls) if f.name not in _RUN_SKIP or cls is not RunConfig]
        close = difflib.get_close_matches(name, names, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else f"; fields: {', '.join(names)}"
        raise SpaceError(f"{cls.__name__} has no field {name!r}{hint}")
    return hints[name]


def _algo_classes(algos) -> list:
    """The config dataclass (an instance's class) of each algorithm name."""
    return [type(_algo_default(a)) for a in algos]


def _algo_default(algo: str):
    return BCConfig.baseline() if not ALGORITHMS[algo].off_policy else algo_config(algo)


def resolve_type(name: str, algos=("col",)):
    """The declared type of ``name`` (the first algorithm's for ``algo.*``); ``SpaceError`` if none."""
    ns, _, rest = name.partition(".")
    if ns not in NAMESPACES or not rest:
        raise SpaceError(f"{name!r}: a parameter is run.FIELD, train.FIELD or algo.FIELD")
    if ns == "run":
        if rest in _RUN_SKIP:
            raise SpaceError(f"{name!r}: set its fields through {'train.*' if rest == 'train' else 'algo.*'}")
        return _field_type(RunConfig, rest)
    if ns == "train":
        return _field_type(TrainConfig, rest)
    typ = None
    for algo, cls in zip(algos, _algo_classes(algos)):
        typ, owner = None, cls
        for part in rest.split("."):
            if owner is None or not is_dataclass(owner):
                raise SpaceError(f"{name!r}: {part!r} is inside a field that is not a dataclass")
            try:
                typ = _field_type(owner, part)
            except SpaceError as e:
                raise SpaceError(f"{name} (run.algo={algo}): {e}") from None
            owner = typ if isinstance(typ, type) and is_dataclass(typ) else None
    if isinstance(typ, type) and is_dataclass(typ):
        raise SpaceError(f"{name!r} is a dataclass: name one of its fields ({name}.FIELD)")
    return typ


def _base_types(typ) -> tuple[list, bool]:
    """(the non-None members of ``typ``, whether None is allowed)."""
    args = typing.get_args(typ) if typing.get_origin(typ) in (typing.Union, types.UnionType) else (typ,)
    return [a for a in args if a is not type(None)], type(None) in args


def convert(text, typ, name: str = "value"):
    """``text`` (a CLI string or a YAML scalar / list) as a value of ``typ``; ``SpaceError`` if not."""
    members, optional = _base_types(typ)
    if optional and (text is None or (isinstance(text, str) and text.lower() in ("none", "null"))):
        return None
    errors = []
    for t in members:
        try:
            return _convert_one(text, t)
        except (TypeError, ValueError) as e:
            errors.append(str(e))
    raise SpaceError(f"{name}: {text!r} is not of type {getattr(typ, '__name__', typ)} ({'; '.join(errors)})")


def _convert_one(text, t):
    if t is bool:
        if isinstance(text, bool):
            return text
        if str(text).lower() in ("true", "1", "yes"):
            return True
        if str(text).lower() in ("false", "0", "no"):
            return False
        raise ValueError("expected true or false")
    if t is int:
        if isinstance(text, bool) or (isinstance(text, float) and not text.is_integer()):
            raise ValueError("expected an integer")
        return int(float(text)) if isinstance(text, str) and "e" in text.lower() else int(text)
    if t is float:
        if isinstance(text, bool):
            raise ValueError("expected a number")
        v = float(text)
        if not math.isfinite(v):
            raise ValueError("expected a finite number")
        return v
    if t is str:
        if not isinstance(text, str):
            raise ValueError("expected a string")
        return text
    if typing.get_origin(t) is tuple:
        (elem, *_), items = typing.get_args(t), text
        if isinstance(text, str):
            items = [x for x in text.replace(" ", "").split("x") if x]
        return tuple(_convert_one(x, elem) for x in items)
    raise ValueError(f"fields of type {t} cannot be swept")


def parse(text: str) -> tuple[str, object]:
    """``NAME=SPEC`` -> (name, spec string); ``SpaceError`` without ``=``."""
    name, sep, spec = text.partition("=")
    if not sep or not name.strip() or not spec.strip():
        raise SpaceError(f"--param {text!r}: expected NAME=SPEC, e.g. algo.actor_lr=loguniform:1e-4:1e-2")
    return name.strip(), spec.strip()


def param(name: str, spec, algos=("col",)) -> Param:
    """The ``Param`` of ``name`` from a spec string (see the module), a YAML list or a scalar."""
    typ = resolve_type(name, algos)
    if isinstance(spec, list):
        return Param(name, "choice", tuple(convert(v, typ, name) for v in spec))
    kind, sep, rest = spec.partition(":") if isinstance(spec, str) else ("", "", "")
    if not sep or kind not in KINDS[1:]:
        return Param(name, "fixed", (convert(spec, typ, name),))
    if kind in ("choice", "grid"):
        vals = [v for v in rest.split(",") if v.strip()]
        if not vals:
            raise SpaceError(f"{name}: {kind} needs at least one value")
        return Param(name, kind, tuple(convert(v.strip(), typ, name) for v in vals))
    bounds = rest.split(":")
    if len(bounds) != 2:
        raise SpaceError(f"{name}: {kind} needs two bounds, {kind}:LOW:HIGH")
    members, _ = _base_types(typ)
    want = float if kind in ("uniform", "loguniform") else int
    if want not in members:
        alt = "int:A:B, logint:A:B" if int in members else "uniform:A:B, loguniform:A:B"
        raise SpaceError(f"{name} is {' | '.join(getattr(m, '__name__', str(m)) for m in members)}: "
                         f"{kind} samples {want.__name__}s; use {alt} or choice:...")
    lo, hi = (convert(b, want, name) for b in bounds)
    if not lo < hi:
        raise SpaceError(f"{name}: {kind} needs LOW < HIGH, got {lo} and {hi}")
    if kind in ("loguniform", "logint") and lo <= 0:
        raise SpaceError(f"{name}: {kind} needs LOW > 0, got {lo}")
    return Param(name, kind, (lo, hi))


def space(specs: dict[str, object]) -> list[Param]:
    """Every ``Param`` of ``{name: spec}``, checked against the configs (``SpaceError``).

    ``run.algo`` goes first: the ``algo.*`` fields are looked up in each algorithm it may take.
    """
    algo_spec = specs.get("run.algo", RunConfig().algo)
    algo_param = param("run.algo", algo_spec)
    algos = algo_param.values
    for a in algos:
        if a not in ALGORITHMS:
            raise SpaceError(f"run.algo: unknown algorithm {a!r}; choose from {', '.join(ALGORITHMS)}")
    out = [algo_param] if "run.algo" in specs else []
    out += [param(name, spec, algos) for name, spec in specs.items() if name != "run.algo"]
    check(out)
    return out


def check(params: list[Param]) -> None:
    """Build the run's configs with every candidate value (one parameter at a time): the
    dataclasses' own validation speaks for a value they refuse."""
    fixed = {p.name: p.values[0] for p in params if p.kind == "fixed"}
    algos = next((p.values for p in params if p.name == "run.algo"), (RunConfig().algo,))
    for p in params:
        for v in p.values:
            for algo in algos:
                try:
                    config({**fixed, "run.algo": algo, p.name: v})
                except SpaceError:
                    raise
                except (TypeError, ValueError) as e:
                    raise SpaceError(f"{p.name}={v!r}: {e}") from None


def config(values: dict[str, object], base: RunConfig | None = None) -> RunConfig:
    """``base`` (default ``RunConfig()``) with ``values`` ({name: value}) applied, validated."""
    base = base or RunConfig()
    run_kw = {k[4:]: v for k, v in values.items() if k.startswith("run.")}
    train_kw = {k[6:]: v for k, v in values.items() if k.startswith("train.")}
    algo_kw: dict = {}
    for k, v in values.items():
        if k.startswith("algo."):  # algo.weights.bc -> {"weights": {"bc": v}}
            *path, leaf = k[5:].split(".")
            node = algo_kw
            for part in path:
                node = node.setdefault(part, {})
            node[leaf] = v
    rc = replace(base, **run_kw, train=replace(base.train, **train_kw))
    overrides = _materialise(_algo_default(rc.algo), {**base.algo_overrides, **algo_kw})
    if ALGORITHMS[rc.algo].off_policy:
        algo_config(rc.algo, **overrides)  # validates them
    else:
        replace(BCConfig.baseline(), **overrides)
    return replace(rc, algo_overrides=overrides)


def _materialise(default, overrides: dict) -> dict:
    """Nested dicts of overrides as the dataclass values of ``default``'s fields."""
    out = {}
    for k, v in overrides.items():
        if isinstance(v, dict):
            out[k] = replace(getattr(default, k), **_materialise(getattr(default, k), v))
        else:
            out[k] = v
    return out


def describe(values: dict[str, object]) -> str:
    """``NAME=VALUE ...`` of a trial (tuples as ``128x128``), the way ``--param`` takes them."""
    def fmt(v):
        if isinstance(v, tuple):
            return "x".join(str(x) for x in v)
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    return " ".join(f"{k}={fmt(v)}" for k, v in values.items())
