"""``col export {minari,lerobot,csv,parquet}`` and ``col import minari`` (registered by ``app.cli``)."""

from __future__ import annotations

import argparse
import json


def add_parsers(sub, store_args: argparse.ArgumentParser) -> None:
    """The export and import subcommands under the ``col`` parser's ``sub``."""
    from col_core import vocab

    exp = sub.add_parser("export", help="a run's data out of the store: Minari, LeRobot v3, CSV, parquet")
    es = exp.add_subparsers(dest="export", required=True)
    run = argparse.ArgumentParser(add_help=False, parents=[store_args])
    run.add_argument("--run", type=int, required=True, help="the run's id (col serve's dashboard, /api/runs)")
    modes = argparse.ArgumentParser(add_help=False)
    modes.add_argument("--modes", nargs="+", choices=vocab.values(vocab.Modality), default=None,
                       help="only episodes of these modes (default all)")
    modes.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    m = es.add_parser("minari", parents=[run, modes], help="a Minari dataset under MINARI_DATASETS_PATH")
    m.add_argument("dataset_id", help="(namespace/)name-v<version>, e.g. col/landing-run3-v0")
    m.add_argument("--format", choices=("hdf5", "arrow"), default="hdf5", help="Minari's storage (default hdf5)")
    lr = es.add_parser("lerobot", parents=[run, modes], help="a LeRobotDataset v3.0 folder")
    lr.add_argument("out", help="the dataset's folder (created)")
    for fmt in ("csv", "parquet"):
        t = es.add_parser(fmt, parents=[run], help=f"episodes, steps and labels as {fmt} tables")
        t.add_argument("out", help="folder for episodes.{0}, steps.{0}, labels.{0}".format(fmt))
    exp.set_defaults(func=_export)

    imp = sub.add_parser("import", help="a dataset into the store as a new run of demonstrations")
    isub = imp.add_subparsers(dest="source", required=True)
    im = isub.add_parser("minari", parents=[store_args], help="a Minari dataset (by id, under MINARI_DATASETS_PATH)")
    im.add_argument("dataset_id")
    im.add_argument("--run-name", default=None, help="the new run's name (default minari:<id>)")
    imp.set_defaults(func=_import)


def _store(args):
    from app.store import Store, default_url

    return Store(args.db or default_url(args.data_dir))


def _export(args: argparse.Namespace) -> int:
    with _store(args) as store:
        if args.export == "minari":
            from app.export.minari import export_minari

            out = export_minari(store, args.run, args.dataset_id, modes=args.modes, data_format=args.format,
                                overwrite=args.overwrite)
        elif args.export == "lerobot":
            from app.export.lerobot import export_lerobot

            out = export_lerobot(store, args.run, args.out, modes=args.modes, overwrite=args.overwrite)
        else:
            from app.export.tables import export_tables

            out = export_tables(store, args.run, args.out, args.export)
    print(json.dumps(out, indent=2))
    return 0


def _import(args: argparse.Namespace) -> int:
    from app.export.importer import import_minari

    with _store(args) as store:
        out = import_minari(store, args.dataset_id, args.run_name)
    print(json.dumps(out, indent=2))
    return 0
