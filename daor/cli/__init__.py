"""The ``daor`` command line. Each command group lives in a module of its own here.

Exit codes: 0 success; 2 bad input or usage, or a full disk (one line on stderr, no
traceback); 1 anything else (a bug: the traceback is printed); 130 interrupted by Ctrl-C
(SIGINT), 143 stopped by SIGTERM, each after the clean-up a Ctrl-C gets.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from daor.common.atomic import no_space_left
from daor.common.errors import InputError, as_flag_message


class _DefaultsFormatter(argparse.HelpFormatter):
    """Help that ends with the option's default, where it has one its text does not name."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default is None or default is False
                or default in ("", [], (), argparse.SUPPRESS) or
                action.option_strings == [] or isinstance(action, argparse._VersionAction)):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else default
        return f"{text} (default {shown})" if text else f"default {shown}"


class _Parser(argparse.ArgumentParser):
    """argparse with daor's one-line usage errors (exit code 2), and defaults in the help."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from daor.cli import data_import, data_sim, data_store

    parser = _Parser(
        prog="daor",
        description="Deep active object recognition: learn which views identify an object fastest.",
    )
    from daor import __version__

    parser.add_argument("--version", action="version", version=f"daor {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    commands.required = True
    data = commands.add_parser("data", help="make, import and inspect track stores")
    data_commands = data.add_subparsers(
        dest="data_command", metavar="DATA_COMMAND", parser_class=_Parser
    )
    data_commands.required = True
    for module in (data_store, data_sim, data_import):
        module.register(data_commands)
    for module in _top_level_modules():
        module.register(commands)
    return parser


def _top_level_modules() -> list:
    """The command modules after `data`, in the order of the architecture."""
    import importlib

    names = ["train", "plan", "evaluate", "export", "experiments", "report", "ros"]
    modules = []
    for name in names:
        try:
            modules.append(importlib.import_module(f"daor.cli.{name}"))
        except ModuleNotFoundError as err:
            if err.name != f"daor.cli.{name}":
                raise
    return modules


def one_line(message: str) -> str:
    """`message` with line breaks escaped (a file name may hold one), so it stays one line."""
    return message.replace("\n", "\\n").replace("\r", "\\r")


def _show(caught: list[warnings.WarningMessage]) -> None:
    """The warnings libraries raised during a command that succeeded, each once, one line."""
    for text in dict.fromkeys(one_line(f"{w.category.__name__}: {w.message}") for w in caught):
        sys.stderr.write(f"daor: warning: {text}\n")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, as Ctrl-C is: clean-up code runs (temporaries
    deleted, worker pools stopped) and what was being written is left as it was."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Terminated()


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    """SIGTERM raises `Terminated` while a command runs, where it would kill the process
    outright (its default) and this is the main thread."""
    ours = (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL)
    if ours:
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        if ours:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code.

    Warnings raised by libraries are held back while the command runs: shown one line each
    after it succeeds, dropped where it fails, so that an error stays one line (deprecation
    warnings, which are for developers, never). A command that sets `exit_at_once` (`daor
    ros`, once its node has shut down) ends the process right after: the interpreter's own
    teardown of torch and DDS takes seconds on a loaded machine, and a launch system waits
    for the node to be gone.
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else None  # `daor ros`
    args = parser.parse_args(argv if ros_args is None else argv[: argv.index("--ros-args")])
    args.ros_args = ros_args
    try:
        with _sigterm_raises(), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            for developers_only in (DeprecationWarning, PendingDeprecationWarning):
                warnings.simplefilter("ignore", developers_only)
            code = args.func(args)
        _show(caught)
        if getattr(args, "exit_at_once", False):
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(int(code or 0))
    except InputError as err:
        message = as_flag_message(str(err), getattr(args, "flag_names", None))
        sys.stderr.write(f"daor: error: {one_line(message)}\n")
        return 2
    except KeyboardInterrupt as err:  # 128 + the signal, as a shell reports it
        terminated = isinstance(err, Terminated)
        sys.stderr.write(f"daor: {'terminated' if terminated else 'interrupted'}\n")
        return 128 + (signal.SIGTERM if terminated else signal.SIGINT)
    except BrokenPipeError:  # e.g. `daor data info X | head`
        sys.stderr.close()
        return 0
    except Exception as err:
        full = no_space_left(err)
        if full is not None:  # what was being written is left as it was: writes are atomic
            where = f" writing {full.filename}" if full.filename else ""
            sys.stderr.write(f"daor: error: no space left on the disk{one_line(where)} "
                             f"({full.strerror})\n")
            return 2
        traceback.print_exc()
        return 1
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
