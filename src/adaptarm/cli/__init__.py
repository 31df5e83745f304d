"""The ``adaptarm`` command line.

Every user error is one line on stderr, ``adaptarm: error: <file>: <key>: <problem>``, with
exit code 2 and no traceback. A diverged simulation exits with code 1 after writing its
partial results.

This module is what the console script (and ``python -m adaptarm.cli``) imports first, and it
is kept small: when ``adaptarm serve`` runs, the command is handed to it
(:mod:`adaptarm.tools.client`) before anything else is imported, so only this module, the
package's facade and the client are loaded. Otherwise :func:`adaptarm.cli.commands.main` runs
the command here. The commands (``cmd_run``, ``make_parser``, ...) are reachable from this
module as before.
"""

from __future__ import annotations

import sys

__all__ = [
    "cmd_animate",
    "cmd_bench",
    "cmd_compare",
    "cmd_calibrate",
    "cmd_estimate",
    "cmd_excite",
    "cmd_inspect",
    "cmd_reproduce",
    "cmd_robots",
    "cmd_run",
    "cmd_scenario_doc",
    "cmd_serve",
    "cmd_sweep",
    "cmd_sweep_report",
    "main",
    "make_parser",
]


def main(argv: list[str] | None = None, *, _server: bool = False) -> int:
    """Run one command (``argv``, default ``sys.argv[1:]``); its exit status.

    With ``argv`` omitted (the console script) the command goes to a running ``adaptarm
    serve`` if one takes it, and runs in this process otherwise.
    """
    if argv is None and sys.argv[1:2] != ["serve"]:
        from adaptarm.tools.client import forward

        try:
            code = forward(sys.argv[1:])
        except KeyboardInterrupt:  # Ctrl-C before the server took the command
            print("adaptarm: interrupted; completed outputs were kept", file=sys.stderr)
            return 130
        if code is not None:
            return code
    from adaptarm.cli.commands import main as run

    return run(argv, _server=_server)


def __getattr__(name: str):
    if name in __all__:
        from adaptarm.cli import commands

        return getattr(commands, name)
    raise AttributeError(f"module 'adaptarm.cli' has no attribute {name!r}")
