"""The `cloudsketch` command: run services, build an index, search, run the demo.

Commands that print results take --json: one JSON document on stdout, anything for people on
stderr. Logs go to stderr at CLOUDSKETCH_LOG_LEVEL (-v, -vv or --log-level win; `serve` and `up`
log each call at INFO, the rest warnings only) in CLOUDSKETCH_LOG_FORMAT (text or json).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _serve(args) -> int:
    from .services import SERVICES, run_service

    if args.service not in SERVICES:
        sys.exit(f"unknown service {args.service!r}; choose from {', '.join(SERVICES)}")
    run_service(args.service, args.config, port=args.port, metrics_port=args.metrics_port)
    return 0


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cloudsketch")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def _index_build(args) -> int:
    from services.retrieval.build import BuildPlan, build_index
    from services.retrieval.shards import build_shard, parse_shard

    start = time.perf_counter()
    servers = args.render_server or ()
    try:
        if args.shard is not None:  # one shard's drawings and descriptor inputs; `index merge` indexes them
            if args.sketches is not None:
                sys.exit("index build: --sketches calibrates a whole index: pass it to `index merge`")
            if args.fit_models is not None:
                sys.exit("index build: a shard is not fitted: pass --fit-models to `index merge`")
            plan = BuildPlan.of(args.models, args.descriptor, args.view_set, args.vocab_size, args.config)
            shard = build_shard(
                plan,
                args.out,
                parse_shard(args.shard),
                args.workers,
                servers,
                args.send_meshes,
                not (args.quiet or args.json),
            )
            summary = {
                "shard": str(shard.path),
                "models": shard.models,
                "seconds": round(shard.seconds, 1),
                "stages_s": _rounded(shard.stages),
            }
            print(
                json.dumps(summary) if args.json else f"wrote {shard.models} models into {shard.path}",
                file=sys.stdout if args.json else sys.stderr,
            )
            return 0
        built = build_index(
            args.models,
            args.out,
            descriptor=args.descriptor,
            backend=args.backend,
            view_set=args.view_set,
            workers=args.workers,
            config_path=args.config,
            vocab_size=args.vocab_size,
            progress=not (args.quiet or args.json),
            render_servers=servers,
            send_meshes=args.send_meshes,
            fit_models=args.fit_models,
        )
    except ValueError as exc:  # RenderServiceError too
        sys.exit(f"index build: {exc}")
    return _built(args, built, start)


def _index_merge(args) -> int:
    from services.retrieval.shards import merge_shards, wait_for_shards

    start = time.perf_counter()
    try:
        if args.wait:
            wait_for_shards(args.shards, args.wait)
        built = merge_shards(
            args.shards, args.out, backend=args.backend, config_path=args.config, fit_models=args.fit_models
        )
    except ValueError as exc:
        sys.exit(f"index merge: {exc}")
    return _built(args, built, start)


FIT_MODELS_HELP = (
    "fit the descriptor on at most N models spread over the listing, encode every one "
    "(default from config: [retrieval] fit_models)"
)


def _rounded(stages: dict) -> dict:
    return {k: round(v, 2) for k, v in stages.items()}


def _built(args, built, start: float) -> int:
    """The summary of a built index (and its calibration with --sketches)."""
    if not (args.quiet or args.json):  # the human summary goes to stderr; --json prints only the JSON
        print(
            f"indexed {built.models} models x {built.views_per_model} views into {args.out} "
            f"(render+features {built.render_s:.1f} s, train+encode {built.train_s:.1f} s)",
            file=sys.stderr,
        )
    result = {
        "index": str(args.out),
        **built.index.info(),
        "seconds": round(time.perf_counter() - start, 1),
        # draw, describe: summed over the models (seconds in their workers); fit, encode: this process
        "stages_s": _rounded(built.stages),
    }
    calibration = None
    if args.sketches is not None:  # then calibrate it, as `cloudsketch index calibrate` would
        from .calibrate import calibrate_index

        calibration = calibrate_index(args.out, args.sketches, args.config)
    if args.json:
        print(json.dumps({**result, "calibration": calibration}, default=str))
    elif calibration is not None:
        print(json.dumps(calibration))
    return 0


def _calibrate(args) -> int:
    from .calibrate import run_calibrate

    return run_calibrate(args)


def _search(args) -> int:
    from .search import run_search

    return run_search(args)


def _up(args) -> int:
    from .up import run_up

    return run_up(args)


EVALUATIONS = {"retrieval": "bench.eval_retrieval", "reconstruction": "bench.reconstruction", "loop": "bench.eval_loop"}


def _eval(args) -> int:
    import importlib

    options = [*args.options, "--json"] if args.json and "--json" not in args.options else args.options
    return importlib.import_module(EVALUATIONS[args.what]).main(options) or 0


def _demo(args) -> int:
    from .demo import run_demo

    return run_demo(args)


def _demo_models(args) -> int:
    from .demo import run_demo_models

    return run_demo_models(args)


def _qt(args) -> int:
    from clients.qt_client.app import run  # lazily: PySide6 loads only for this command

    return run(args.server, args.embedded, args.token, ca=args.ca)


def build_parser() -> argparse.ArgumentParser:
    from services.core.logs import FORMATS

    p = argparse.ArgumentParser(
        prog="cloudsketch", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    p.add_argument("--config", type=Path, default=None, help="TOML config file (else CLOUDSKETCH_CONFIG)")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log more: -v INFO, -vv DEBUG")
    p.add_argument("--log-level", default=None, help="DEBUG, INFO, WARNING or ERROR (else CLOUDSKETCH_LOG_LEVEL)")
    p.add_argument("--log-format", choices=FORMATS, default=None, help="else CLOUDSKETCH_LOG_FORMAT, else text")
    p.set_defaults(default_log_level="WARNING", json=False)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("serve", help="run one service until SIGTERM/Ctrl-C")
    s.add_argument("service", help="render, retrieval, align or session")
    s.add_argument("--port", type=int, default=None)
    s.add_argument(
        "--metrics-port", type=int, default=None, help="Prometheus /metrics port (0: none; default from config)"
    )
    s.set_defaults(func=_serve, default_log_level="INFO")

    idx = sub.add_parser("index", help="build or inspect a sketch index").add_subparsers(
        dest="index_cmd", required=True
    )
    b = idx.add_parser("build", help="render every view of every model and index the line drawings")
    b.add_argument("--models", type=Path, required=True, help="folder of <Category>/<model>.<ext>")
    b.add_argument("--out", type=Path, required=True, help="index directory to write")
    b.add_argument("--descriptor", default=None, help="descriptor plugin (default from config)")
    b.add_argument("--backend", default=None, help="index backend plugin (default from config)")
    b.add_argument("--view-set", default=None, help="opensse-102, polar-142 or fibonacci-N (default from config)")
    b.add_argument("--vocab-size", type=int, default=None)
    b.add_argument("--fit-models", type=int, default=None, help=FIT_MODELS_HELP)
    b.add_argument("--workers", type=int, default=None, help="render processes (default: all cores)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.add_argument("--json", action="store_true", help="print the index's summary (and calibration) as JSON")
    b.add_argument(
        "--sketches",
        type=Path,
        default=None,
        help="folder of <Category>/<name>.png sketches: calibrate the new index with them (see calibrate)",
    )
    b.add_argument(
        "--render-server",
        action="append",
        default=None,
        metavar="HOST:PORT",
        help="draw and describe on this render service instead of local processes (repeatable; a DNS "
        "name such as dns:///render:50051 spreads calls over its replicas)",
    )
    b.add_argument(
        "--send-meshes",
        action="store_true",
        help="with --render-server: send each model's file (default: its id, read from the render "
        "service's own model store, CLOUDSKETCH_RENDER_MODEL_DIR: the same shared store)",
    )
    b.add_argument(
        "--shard",
        default=None,
        metavar="I/N",
        help="draw and describe only shard I of N (models I, I+N, ...) into the directory --out; "
        "`index merge` indexes all N",
    )
    b.set_defaults(func=_index_build)
    m = idx.add_parser("merge", help="fit the descriptor on the shards of `index build --shard` and write the index")
    m.add_argument("--shards", type=Path, required=True, help="directory the shards were written into")
    m.add_argument("--out", type=Path, required=True, help="index directory to write")
    m.add_argument("--backend", default=None, help="index backend plugin (default from config)")
    m.add_argument("--wait", type=float, default=0.0, help="seconds to wait for every shard to be written")
    m.add_argument("--fit-models", type=int, default=None, help=FIT_MODELS_HELP)
    m.add_argument("--quiet", action="store_true")
    m.add_argument("--json", action="store_true", help="print the index's summary as JSON")
    m.add_argument("--sketches", type=Path, default=None, help="calibrate the new index with these sketches")
    m.set_defaults(func=_index_merge)
    c = idx.add_parser(
        "calibrate",
        help="measure from people's sketches which categories to search turned or "
        "with an offset; writes them into the index",
    )
    c.add_argument("--index", type=Path, required=True, help="index directory (updated unless --dry-run)")
    c.add_argument("--sketches", type=Path, required=True, help="folder of <Category>/<name>.png sketches")
    c.add_argument(
        "--candidates", default=None, help="quarter turns to try (degrees, comma-separated; default 90,180,270)"
    )
    c.add_argument(
        "--offsets", default=None, help="category offsets to try (comma-separated; default 0.01,0.02,0.03; '' for none)"
    )
    c.add_argument(
        "--min-gain", type=int, default=None, help="sketches of its category a change must put right (default 2)"
    )
    c.add_argument("--dry-run", action="store_true", help="print the result, leave the index as it is")
    c.add_argument("--json", action="store_true", help="the result as JSON (it always is: for scripts that say so)")
    c.set_defaults(func=_calibrate)

    q = sub.add_parser("search", help="retrieve models for sketch images; one JSON line per sketch")
    q.add_argument("sketches", nargs="+", type=Path)
    q.add_argument("--top", type=int, default=10)
    q.add_argument("--category", default="")
    q.add_argument("--json", action="store_true", help="JSON lines (the stable format for programs)")
    where = q.add_mutually_exclusive_group()
    where.add_argument("--index", type=Path, help="search this index directory in-process")
    where.add_argument("--server", default=None, help="retrieval service HOST:PORT (default from config)")
    q.add_argument("--timeout", type=float, default=30.0)
    q.add_argument("--ca", type=Path, default=None, help="CA certificate of a TLS server (default: CLOUDSKETCH_CA)")
    q.set_defaults(func=_search)

    u = sub.add_parser("up", help="start render, retrieval, align and session on this machine")
    u.add_argument("--models", type=Path, default=None, help="model store folder (<Category>/<model>.<ext>)")
    u.add_argument("--index", type=Path, default=None, help="index directory from `cloudsketch index build`")
    u.add_argument("--any-port", action="store_true", help="free ports instead of the configured ones")
    u.add_argument(
        "--tls",
        type=Path,
        default=None,
        metavar="DIR",
        help="serve TLS with the CA and certificate in DIR (made there when absent)",
    )
    u.add_argument(
        "--redis-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="where the private Redis keeps sessions (default ~/.local/share/cloudsketch/redis)",
    )
    u.set_defaults(func=_up, default_log_level="INFO")

    from .session_cmd import add_parser as add_session_parser
    from .token_cmd import add_parser as add_token_parser

    add_session_parser(sub)
    add_token_parser(sub)

    ev = sub.add_parser(
        "eval",
        help="measure retrieval, the loop or the reconstruction baseline (bench/); "
        "`cloudsketch eval retrieval --help` lists the options",
    )
    ev.add_argument("--json", action="store_true", help="print the results as one JSON document, no table")
    ev.add_argument("what", choices=sorted(EVALUATIONS))
    ev.add_argument("options", nargs=argparse.REMAINDER, help="passed to the evaluation")
    ev.set_defaults(func=_eval)

    d = sub.add_parser("demo", help="build a small database, sketch, retrieve, align: the whole loop")
    d.add_argument("--out", type=Path, default=Path("out/demo"))
    d.add_argument("--models", type=Path, default=None, help="use this model folder instead of the built-in one")
    d.add_argument("--seed", type=int, default=7)
    d.add_argument("--json", action="store_true", help="print the summary as JSON (progress to stderr)")
    d.set_defaults(func=_demo)

    m = sub.add_parser(
        "demo-models", help="write the demo's parametric models as a model store (and a contact sheet of them)"
    )
    m.add_argument("--out", type=Path, required=True, help="database folder to write")
    m.add_argument("--variants", type=int, default=6, help="variants per category")
    m.add_argument("--format", default="off", help="mesh format of the files")
    m.add_argument("--sheet", type=Path, default=None, help="also write a contact sheet PNG")
    m.add_argument("--style", default="lines", choices=("lines", "shaded", "both"), help="the sheet's tiles")
    m.set_defaults(func=_demo_models)

    from clients.qt_client import add_arguments as add_qt_arguments  # Qt-free: PySide6 loads in _qt only

    g = sub.add_parser("qt", help="the desktop client (PySide6): sketch over the cloud, retrieve, align, export")
    add_qt_arguments(g)
    g.set_defaults(func=_qt)
    return p


def configure_logging(args) -> None:
    """--log-level, else -v/-vv, else CLOUDSKETCH_LOG_LEVEL, else the command's default."""
    from services.core.logs import configure

    level = args.log_level or {0: None, 1: "INFO"}.get(args.verbose, "DEBUG")
    try:
        configure(args.default_log_level, level, args.log_format)
    except ValueError as exc:
        sys.exit(f"cloudsketch: {exc}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
