"""``col serve``: the trainer web app (FastAPI on 127.0.0.1:8000, viser view, store, worker).

Its command line is generated from ``ServeConfig`` (``col_core/cli.py``): the flags are its
fields, the defaults those of the server's ``Settings`` (``app/settings.py``) where the two
share one, and every check runs at parse time, before torch, the sim or uvicorn is imported, so a
bad value exits 2 with a message at once. ``ServeConfig.settings()`` is what the server gets.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from app.settings import Settings
from col_core import vocab
from col_core.cli import Opt, every, parse

#: One flag per switch, the one that flips its default (``--no-gusts``, ``--new-run``), as before.
Off = tyro.conf.FlagCreatePairsOff


@dataclass(frozen=True)
class ServeConfig:
    """The trainer web app: FastAPI, the 3D view, the store and the training worker."""

    host: str = Settings.host
    """Bind address (default: loopback only; another host turns sign-in on)."""
    port: int = 8000
    """The app's port (http, or https with --tls-cert)."""
    allowed_host: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = Settings.allowed_hosts
    """Another name the Host header may carry (a reverse proxy's, a LAN name); repeatable. The
    bound names always are (loopback: 127.0.0.1, localhost, [::1])."""
    viser_port: int = Settings.viser_port
    """The 3D view's own port, on 127.0.0.1 only (moves up if taken); browsers reach it through
    this server at /view/."""
    db: str | None = None
    """SQLAlchemy URL (default: SQLite file <data-dir>/col.db)."""
    data_dir: str = "data"
    """Where the store, checkpoints and logs go (relative to the working directory)."""
    new_run: Annotated[bool, Off] = Settings.new_run
    """Start a new run instead of resuming the latest."""
    run_name: str | None = Settings.run_name
    """The new run's name (default: the time)."""
    mode: str = Settings.mode
    """The modality the sim starts in."""
    switching: str = Settings.switching
    """Who moves the run through demonstration -> intervention -> evaluation -> RL (advantage:
    the worker trains a critic beside BC from the start)."""
    budget: tuple[int, int, int] | None = Settings.budget
    """Episodes per stage (demonstrations, interventions, evaluations) for --switching budget
    (default 4 4 10); RL follows."""
    request_rate: float = Settings.request_rate
    """Requested-intervention mode: target share of agent steps on which the agent asks for help,
    in (0, 1) (the page changes it live)."""
    gusts: Annotated[bool, Off] = Settings.gusts
    """Gusts in the sim (``--no-gusts``: calm air)."""
    history: int = Settings.history
    """Observation history of a new run's policies: the last K observations and actions besides
    the current one (0: memoryless)."""
    delay_compensation: float | None = None
    """The worker's BC imitates the trainer's action S seconds after each observation (their
    reaction delay plus the video's; default 0.3; 0: the seed's pairs)."""
    seed: int = Settings.seed
    """Seed of the sim's episodes."""
    worker: Annotated[bool, Off] = Settings.worker
    """Start the training worker (``--no-worker``: do not)."""
    viewer: Annotated[bool, Off] = Settings.viewer
    """Start the 3D view (``--no-viewer``: do not)."""
    auth: Literal["on", "off", "auto"] = "auto"
    """Sign-in with tokens (auto: on unless --host is loopback; off is refused on a non-loopback
    host)."""
    tls_cert: str | None = None
    """Serve https and wss with this PEM certificate (with --tls-key; `col tls-selfsigned`)."""
    tls_key: str | None = None
    """The certificate's PEM private key."""
    pace: float = Settings.pace
    """Benchmarks: the sim at this many times real time, in (0, 100]."""
    worker_args: str = ""
    """Tests and benchmarks: extra arguments of the training worker, e.g. "--ac-pretrain-steps 50"
    (``python -m app.worker --help``)."""

    def __post_init__(self) -> None:
        from app.auth import resolve_mode
        from app.security import allowed_hosts

        if not 0 < self.port < 65536 or not 0 < self.viser_port < 65536:
            raise ValueError("ports must be in 1..65535")
        if not 0 < self.pace <= 100:
            raise ValueError("--pace must be in (0, 100]")
        if not 0.0 < self.request_rate < 1.0:
            raise ValueError(f"--request-rate must be in (0, 1), got {self.request_rate}")
        if self.budget is not None and min(self.budget) < 0:
            raise ValueError("--budget episode counts must be >= 0")
        resolve_mode(self.auth, self.host)  # refuses auth off on a non-loopback host
        allowed_hosts(self.host, self.allowed_host)  # refuses a malformed --allowed-host
        self.tls()
        if self.delay_compensation is not None:
            from col_core.learn.delay import reaction_steps

            try:
                reaction_steps(self.delay_compensation, 1.0)
            except ValueError as e:
                raise ValueError(f"--delay-compensation: {e}") from None
        try:
            shlex.split(self.worker_args)
        except ValueError as e:
            raise ValueError(f"--worker-args: {e}") from None

    def tls(self) -> tuple[str, str] | None:
        """``--tls-cert`` and ``--tls-key``: both or neither, each an existing file."""
        if self.tls_cert is None and self.tls_key is None:
            return None
        if self.tls_cert is None or self.tls_key is None:
            raise ValueError("--tls-cert and --tls-key go together")
        for flag, f in (("--tls-cert", self.tls_cert), ("--tls-key", self.tls_key)):
            if not Path(f).is_file():
                raise ValueError(f"{flag}: no file {f}")
        return self.tls_cert, self.tls_key

    def settings(self) -> Settings:
        """The server's settings (``auth`` resolved; the worker's arguments split, with
        ``--delay-compensation`` passed on to it)."""
        delay = () if self.delay_compensation is None else ("--delay-compensation", repr(float(self.delay_compensation)))
        return Settings(db=self.db or "", data_dir=Path(self.data_dir), host=self.host,
                        allowed_hosts=self.allowed_host, viser_port=self.viser_port, viewer=self.viewer,
                        worker=self.worker, new_run=self.new_run, run_name=self.run_name, gusts=self.gusts,
                        history=self.history, seed=self.seed, mode=self.mode, switching=self.switching,
                        pace=self.pace, auth=self.auth, request_rate=self.request_rate, budget=self.budget,
                        worker_args=tuple(shlex.split(self.worker_args)) + delay)


#: How the fields appear: choices from the vocabulary, the argparse metavars of before.
SHOWN = {ServeConfig: every(ServeConfig, allowed_host=Opt(metavar="NAME[:PORT]"),
                            mode=Opt(choices=vocab.values(vocab.Modality)),
                            switching=Opt(choices=vocab.values(vocab.Switching)),
                            budget=Opt(metavar="DEMOS INTERVENTIONS EVALUATIONS"),
                            request_rate=Opt(metavar="RATE"), history=Opt(metavar="K"),
                            delay_compensation=Opt(metavar="S"), db=Opt(metavar="URL"),
                            tls_cert=Opt(metavar="FILE"), tls_key=Opt(metavar="FILE"),
                            worker_args=Opt(metavar="ARGS"))}


def options(argv: list[str] | None = None) -> ServeConfig:
    """``col serve``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(ServeConfig, argv, prog="col serve", description=__doc__.splitlines()[0], shown=SHOWN)


def main(argv: list[str] | None = None) -> int:
    import logging

    a = options(argv)  # every check done: only now torch, the sim and uvicorn
    import torch
    import uvicorn

    from app.control import MAX_MESSAGE_BYTES
    from app.main import create_app

    torch.set_num_threads(1)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings, tls = a.settings(), a.tls()
    from sqlalchemy.engine import make_url

    store = make_url(settings.db_url()).render_as_string(hide_password=True)
    scheme = "https" if tls else "http"
    print(f"col trainer on {scheme}://{a.host}:{a.port}/  (store: {store}, sign-in {settings.auth})", flush=True)
    # No access log: its lines carry query strings, and the websocket may pass ?token=. A frame over
    # the message limit closes the connection (1009) before it is ever buffered whole.
    uvicorn.run(create_app(settings), host=a.host, port=a.port, log_level="warning", access_log=False,
                ws_max_size=MAX_MESSAGE_BYTES, ws_ping_interval=20,
                ssl_certfile=tls[0] if tls else None, ssl_keyfile=tls[1] if tls else None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
