"""``mail serve POLICY --protocol openpi|groot [--host 127.0.0.1] [--port N] [--max-batch N]``.

Exposes any registered policy over a registered wire protocol, bound to loopback unless
``--host`` says otherwise, so the benchmark can run through the remote path. Each
concurrent client (rollout worker) gets its own policy instance (``--sessions``), so a
stateful policy gives the same chunks as in-process; with ``--max-batch`` their concurrent
queries run as one batch (``act_batch``), still each on its own instance. Prints one line
``serving POLICY over PROTOCOL on HOST:PORT`` (flushed) once the port is bound.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

import yaml

from ..plugins import PluginError, get_manager, load_config


def add_parser(sub) -> None:
    p = sub.add_parser("serve", help="expose a policy over openpi's or GR00T's wire protocol")
    p.add_argument("policy", help="registered policy name (see `mail plugins`)")
    p.add_argument("--protocol", required=True,
                   help="registered protocol, e.g. openpi or groot (see `mail plugins`)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default loopback)")
    p.add_argument("--port", type=int, default=None,
                   help="TCP port (default: the protocol's usual one; 0: any free port)")
    p.add_argument("--config", help="YAML file with the policy's config")
    p.add_argument("--sessions", type=int, default=os.cpu_count() or 1,
                   help="policy instances, one per concurrent client (rollout worker), made "
                        "on demand (default: number of cores, like `mail run --workers`); "
                        "use 1 for a policy too big to hold twice")
    p.add_argument("--max-batch", type=int, default=1,
                   help="answer up to N concurrent clients' queries in one batch (the policy "
                        "must implement mail_sdk.Batched; each client still gets its own "
                        "instance's exact chunks); default 1: one query at a time")
    p.add_argument("--max-wait-ms", type=float, default=5.0,
                   help="how long a query waits for other clients' before its batch runs "
                        "(default 5)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="protocol option (YAML value), e.g. api_key=secret; repeatable")
    p.set_defaults(func=run)


def _options(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"mail serve: --option expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def run(args) -> int:
    from ..serving import serve

    try:
        config = load_config(args.config) if args.config else {}
    except PluginError as e:
        print(f"mail serve: {e}", file=sys.stderr)
        return 1
    options = _options(args.option)
    if args.port is not None:
        options["port"] = args.port
    manager = get_manager()
    try:
        manager.get("protocols", args.protocol)  # fail on a typo before loading a model
        policy = manager.make("policies", args.policy, **config)
        server = serve(policy, args.protocol, host=args.host, name=args.policy,
                       factory=lambda: manager.make("policies", args.policy, **config),
                       sessions=max(args.sessions, 1), max_batch=args.max_batch,
                       max_wait_ms=args.max_wait_ms,
                       **{k: v for k, v in options.items() if k != "host"})
    except (PluginError, OSError, ValueError) as e:
        print(f"mail serve: {e}", file=sys.stderr)
        return 1
    host, port = server.address
    print(f"serving {args.policy} over {args.protocol} on {host}:{port}", flush=True)

    stop, signalled = threading.Event(), threading.Event()
    ended: list[BaseException | None] = []  # set when the serving loop returns or dies

    def _stop(signum, frame):  # noqa: ARG001
        signalled.set()
        stop.set()

    def _serve() -> None:
        try:
            server.serve_forever()
            ended.append(None)  # a `kill` request (where enabled) ends the loop cleanly
        except BaseException as e:  # noqa: BLE001 — reported below, exit status 1
            ended.append(e)
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    threading.Thread(target=_serve, daemon=True, name="mail-serve").start()
    try:
        while not stop.wait(0.5):
            pass
    finally:
        server.close()
        close = getattr(policy, "close", None)
        if callable(close):
            close()
    if ended and ended[0] is not None and not signalled.is_set():
        e = ended[0]
        print(f"mail serve: the serving loop died: {type(e).__name__}: {e}", file=sys.stderr,
              flush=True)
        return 1
    print("mail serve: stopped" + (" (kill request)" if ended else ""), flush=True)
    return 0
