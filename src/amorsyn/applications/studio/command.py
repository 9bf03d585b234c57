"""``amorsyn serve``: the studio, a local web page on the shipped models (registered in ``amorsyn.cli.commands``).

Only argparse and the standard library at module level: ``amorsyn --help`` imports this module.
"""

from __future__ import annotations

import argparse

LOOPBACK_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    """Whether ``host`` only listens on this machine."""
    import ipaddress

    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ServeCommand:
    """``amorsyn serve [--port P] [--host H] [--allow-host NAME] [--quiet]``: the studio on http://HOST:PORT/."""

    name = "serve"
    help = "the studio: move a goal in a local web page and see the synthesized design at once"

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        p.add_argument("--port", type=int, default=8000, help="TCP port (default: 8000)")
        p.add_argument(
            "--host",
            default="127.0.0.1",
            help="address to listen on (default: 127.0.0.1, this machine only; any other prints a warning)",
        )
        p.add_argument(
            "--allow-host",
            action="append",
            default=[],
            metavar="NAME",
            help="a name the page may be opened by besides 127.0.0.1, localhost and --host "
            "(repeatable; other Host headers are refused, against DNS rebinding)",
        )
        p.add_argument("--quiet", action="store_true", help="print nothing but warnings and errors")

    def run(self, args: argparse.Namespace) -> int:
        import sys

        if not 0 <= args.port <= 65535:
            raise ValueError(f"--port must be in 0..65535, got {args.port}")
        if not is_loopback(args.host):
            print(
                f"amorsyn serve: warning: listening on {args.host}, reachable from other machines; "
                "the studio has no authentication",
                file=sys.stderr,
            )
        try:
            import uvicorn

            from .app import create_app
            from .guard import host_name
        except ImportError as e:
            raise ValueError(
                f'the studio needs the studio extra ({e.name} is missing): pip install "amorsyn[studio]"'
            ) from None

        import threading
        import time

        hosts = [args.host, *args.allow_host]
        app = create_app(warm=False, hosts=hosts)
        server = uvicorn.Server(
            uvicorn.Config(app, host=args.host, port=args.port, log_level="warning", access_log=False)
        )

        def warm_up_once_listening() -> None:
            # importing PyTorch and loading the models holds the interpreter for seconds: only
            # once the socket listens, so that the first page answers at once
            while not (server.started or server.should_exit):
                time.sleep(0.01)
            app.state.engine.warm_up()

        warming = threading.Thread(target=warm_up_once_listening, name="amorsyn-studio-warm-up", daemon=True)
        warming.start()
        url = f"http://{host_name(args.host)}:{args.port}/"
        if not args.quiet:
            print(f"amorsyn studio on {url} (Ctrl-C stops it)", flush=True)
        try:
            server.run()
        except KeyboardInterrupt:  # uvicorn shuts down cleanly, then raises the Ctrl-C again
            pass
        # a warm-up still inside PyTorch or numba when the interpreter exits aborts the process
        # ("terminate called without an active exception"): let it finish first
        server.should_exit = True  # a warm-up still waiting for the socket stops waiting
        warming.join()
        if not args.quiet:
            print(f"amorsyn studio stopped; {url} no longer answers (open pages say so)", flush=True)
        return 0
