"""Command lines generated from the config dataclasses (tyro, as cleanrl does).

A command's options are the fields of a frozen config dataclass: the flag is the field's name
(``demo_episodes`` -> ``--demo-episodes``), the default is the field's default (or that of the
command's default instance), the help text is the docstring under the field. So each default
and each sentence of help lives in one place, the config, and a drift between a CLI and its
config cannot happen.

Most configs hold more than a command should show (nested learner configs, fields the command
sets itself, such as a bench's per-participant seed). A command therefore names the fields it
shows, per config class, with an :class:`Opt` each (a spelling, aliases, choices, a metavar);
every other field keeps its default and is left off the command line::

    @dataclass(frozen=True)
    class CycleBench:
        cycle: Annotated[FullCycleConfig, flat] = FullCycleConfig()
        participants: int = 5
        \"\"\"Simulated participants.\"\"\"

    a = parse(CycleBench, argv, prog="col bench cycle",
              shown={FullCycleConfig: {"demo_episodes": Opt(), "history": Opt(metavar="K")}})

A bad value exits with code 2 and a message, a config's own ``__post_init__`` check too.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal, TypeVar, get_origin

import tyro
from tyro.constructors import ConstructorRegistry, StructConstructorSpec

T = TypeVar("T")

#: Annotation of a nested config field whose options carry no prefix (``--env-steps``, not
#: ``--train.env-steps``).
flat = tyro.conf.arg(name="")


@dataclasses.dataclass(frozen=True)
class Opt:
    """How one config field appears on a command line (everything optional)."""

    name: str | None = None
    """The flag without its dashes (default: the field's name, ``_`` -> ``-``); ``""`` on a nested
    config: its options without a prefix."""
    aliases: tuple[str, ...] = ()
    """Other spellings, with their dashes (``("--env",)``), e.g. the one a command had before."""
    choices: tuple | None = None
    """The allowed values of a field typed ``str`` (or each item's of a ``tuple[str, ...]``) whose
    valid values live elsewhere."""
    metavar: str | None = None
    help: str | None = None
    """Help text; default: the docstring under the field."""

    def annotate(self, typ: Any) -> Any:
        markers: tuple = ()
        if get_origin(typ) is Annotated:  # keep the field's own markers (e.g. tyro.conf.Positional)
            typ, markers = typ.__origin__, typ.__metadata__
        if self.choices is not None:
            choice = Literal[tuple(self.choices)]  # type: ignore[valid-type]
            if getattr(typ, "__origin__", None) is tuple:  # tuple[str, ...]: several of the choices
                typ = tuple[choice, ...]
            else:
                typ = choice | None if _optional(typ) else choice
        own = any(getattr(m, "metavar", None) for m in markers)  # the field's own tyro.conf.arg(metavar=)
        metavar = self.metavar or (None if own else _optional_metavar(typ))
        arg = tyro.conf.arg(name=self.name, aliases=self.aliases or None, metavar=metavar, help=self.help)
        return Annotated[(typ, *markers, arg)]


def _optional_metavar(typ: Any) -> str | None:
    """The metavar of an optional field ``X | None`` as that of ``X``: tyro would show ``None``
    among the choices (``{None,none,mean_abs}``, ``{None}|INT``). Typing ``None`` still parses to
    None; the help's ``(default: None)`` says that it is the default."""
    if not _optional(typ):
        return None
    inner = [a for a in typ.__args__ if a is not type(None)]
    if len(inner) != 1:
        return None
    if get_origin(inner[0]) is Literal:
        return "{" + ",".join(str(c) for c in inner[0].__args__) + "}"
    return {int: "INT", float: "FLOAT", str: "STR"}.get(inner[0])


Shown = Mapping[type, Mapping[str, Opt]]
"""Per config class, the fields a command shows and how; a class not named shows every field."""


def every(cls: type, **opts: Opt) -> dict[str, Opt]:
    """Every field of ``cls`` shown, those named in ``opts`` as given there."""
    return {f.name: opts.get(f.name, Opt()) for f in dataclasses.fields(cls)}


def _joined(helptext):
    """A field's docstring as one paragraph (tyro keeps some of its line breaks)."""
    if callable(helptext):
        return lambda: _joined(helptext())
    return None if helptext is None else " ".join(helptext.split())


def _optional(typ: Any) -> bool:
    return type(None) in getattr(typ, "__args__", ())


def registry(shown: Shown) -> ConstructorRegistry:
    """A tyro registry that builds each class of ``shown`` from the fields named there only."""
    from tyro.constructors._struct_spec_dataclass import dataclass_rule  # tyro's own rule, then narrowed

    reg = ConstructorRegistry()

    @reg.struct_rule
    def _narrowed(info) -> StructConstructorSpec | None:
        if not dataclasses.is_dataclass(info.type):
            return None
        opts = shown.get(info.type) or every(info.type)  # a class not named: every field
        spec = dataclass_rule(info)
        names = {f.name for f in spec.fields}
        if unknown := set(opts) - names:
            raise TypeError(f"{info.type.__name__} has no field(s) {sorted(unknown)}")
        fields = tuple(dataclasses.replace(f, type=opts[f.name].annotate(f.type), helptext=_joined(f.helptext))
                       if f.name in opts else dataclasses.replace(f, type=Annotated[f.type, tyro.conf.Suppress])
                       for f in spec.fields)
        return StructConstructorSpec(instantiate=spec.instantiate, fields=fields)

    return reg


def parse(cls: type[T], argv: Sequence[str] | None, *, prog: str, description: str | None = None,
          default: T | None = None, shown: Shown | None = None) -> T:
    """``cls`` from the command line ``argv`` (None: ``sys.argv[1:]``); ``--help`` prints the options.

    Exits with code 2 and ``prog: error: ...`` on a bad value, a missing required option or a
    ``ValueError`` of a config's ``__post_init__``."""
    args = _dash_values(sys.argv[1:] if argv is None else list(argv))
    # ``cls`` as the one flat field of a root: tyro boxes a ValueError of the root class itself
    # (wrapping its lines), while one of a nested class reaches the handler below, as every
    # config's does then.
    spec = dataclasses.field() if default is None else dataclasses.field(default_factory=lambda: default)
    root = dataclasses.make_dataclass("Command", [("command", Annotated[cls, flat], spec)], frozen=True)
    try:
        return tyro.cli(root, args=args, prog=prog, description=description or inspect.getdoc(cls),
                        registry=registry(shown or {})).command
    except ValueError as e:  # a config's own validation, after tyro has parsed the values
        error(prog, str(e))


def _dash_values(args: list[str]) -> list[str]:
    """``--flag '--a 1'`` as ``--flag=--a 1``: argparse takes a word that starts with a dash and
    holds a space for a value (``--worker-args "--select-block 0"``), tyro's parser for an unknown
    option."""
    out: list[str] = []
    for arg in args:
        if out and arg.startswith("-") and " " in arg and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def error(prog: str, message: str) -> None:
    """Exit like argparse's ``parser.error``: the message on stderr, code 2."""
    print(f"usage: {prog} [-h] [OPTIONS]\n{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)
