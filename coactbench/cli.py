"""The `coactbench` command: a typer app that registers the command modules in commands/.

Every command raises CoactError subclasses for the user's mistakes and device faults; here
they become one line on stderr and the documented exit code (no traceback unless --debug).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any

import typer
from rich.console import Console

from .errors import CoactError, Interrupted, RecorderFault

app = typer.Typer(
    name="coactbench",
    help="Test bench and characterization suite for co-actuation haptic devices.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
err_console = Console(stderr=True, highlight=False, soft_wrap=True)
_state: dict[str, Any] = {"debug": False}


def _print_version(value: bool) -> None:
    if value:
        from . import __version__

        typer.echo(f"coactbench {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks of errors."),
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    _state["debug"] = debug


def _command_of(args: list[str]) -> str | None:
    """The command a command line names (its first word that is not a root option), if any."""
    return next((a for a in args if not a.startswith("-")), None)


def _register(args: list[str]) -> None:
    """Import the command modules this command line needs: only the named command's (`--version`
    needs none), so that a command does not pay for every other's imports; all of them for the
    root's help, or a name that is no command (click then lists them all). main() may be called
    many times in one process (tests): each module registers once."""
    done: set[str] = _state.setdefault("registered", set())
    if args and args[0] == "--version":
        return
    from .commands import MODULES, register
    from .commands._help import tidy

    name = _command_of(args)
    module = {"import": "importer"}.get(name or "", name)
    wanted = [module] if module in MODULES else list(MODULES)
    for m in wanted:
        if m not in done:
            register(app, m)
            done.add(m)
    tidy(app)


# run's options that take a value: the protocol is the first word after `run` that is neither one nor its value
_RUN_VALUE_OPTIONS = frozenset(
    {"--rig", "--device", "--out", "-o", "--seed", "--operator", "--workers", "--scheduler", "--rt-priority"}
)


def _warm_up_a_sweeps_pool(args: list[str]) -> None:
    """`run` of a sweep on the simulated rig's pool: its fork server started before this process imports
    the command (pool.warm_up_for_sweep), so that the two import the same modules side by side."""
    rest = args[args.index("run") + 1 :]
    protocol: str | None = None
    options: dict[str, str] = {}
    i = 0
    while i < len(rest):
        name, eq, value = rest[i].partition("=")
        if name in _RUN_VALUE_OPTIONS:
            if not eq:
                i += 1
                value = rest[i] if i < len(rest) else ""
            options[name] = value
        elif name.startswith("-"):
            options[name] = ""
        elif protocol is None:
            protocol = name
        i += 1
    off_the_pool = {"--scheduler", "--dry-run", "--help", "--realtime"} & options.keys()
    if protocol is None or off_the_pool or options.get("--workers") == "1" or options.get("--device", "sim") != "sim":
        return
    from .pool import warm_up_for_sweep

    warm_up_for_sweep(protocol)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    args = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in args
    try:
        if _command_of(args) == "run":
            _warm_up_a_sweeps_pool(args)
        _register(args)  # the command's imports: a Ctrl-C during them is one line too
        # standalone mode: click itself reports usage errors (exit 2) and --help
        app(args=args, standalone_mode=True, prog_name="coactbench")
    except CoactError as exc:
        if debug:
            raise
        if isinstance(exc, Interrupted) and argv is None and threading.current_thread() is threading.main_thread():
            # the program stops as asked: a Ctrl-C pressed again now (an impatient user) must not turn the
            # run's clean stop into a traceback on the way out
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            for line in str(exc).splitlines() or [exc.__class__.__name__]:
                err_console.print(f"error: {line}", markup=False)
        except KeyboardInterrupt:
            pass  # the same, called in-process: the error's own exit code still holds
        if isinstance(exc, RecorderFault) and argv is None:
            # the program itself, not a caller: skip the teardown that would free the broken HDF5 handles
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(exc.exit_code)
        return exc.exit_code
    except KeyboardInterrupt:
        err_console.print("interrupted", markup=False)
        return 130
    except SystemExit as exc:
        if exc.code == 130:  # typer's own answer to a Ctrl-C inside a command before a run takes it over: silent
            err_console.print("interrupted", markup=False)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except Exception as exc:
        if debug:
            raise
        err_console.print(
            f"error: internal error: {exc.__class__.__name__}: {exc} (run with --debug for the traceback)", markup=False
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
