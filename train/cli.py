"""The `minebrake` console command: one subcommand per module in `COMMANDS`.

Each module defines ``add_parser(subparsers)`` that registers its subcommand and sets
``func`` (a callable taking the parsed args and returning an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import signal
import sys
import threading
from typing import Any

#: packages of the optional `rl` extra; a command that needs one says how to install it
RL_MODULES = ("torch", "stable_baselines3", "tensorboard", "tqdm", "rich")

COMMANDS = [
    "train.simulate_cmd",
    "train.train_cmd",
    "train.evaluate_cmd",
    "train.benchmark_cmd",
    "train.compare_cmd",
    "train.mass_cmd",
    "train.reproduce_cmd",
    "train.tune_cmd",
    "train.leaderboard_cmd",
    "train.render_cmd",
    "train.falsify_cmd",
    "train.zoo_cmd",
]


def command_line(args: argparse.Namespace) -> str:
    """The command line that `main` ran, as a user would type it (for a report's meta)."""
    return "minebrake " + shlex.join(getattr(args, "argv", None) or [args.command])


#: what `minebrake --help` says first
DESCRIPTION = ("Brake an underground mine train within the 40 m the mine safety standard allows: "
               "simulate a braking run, train a learned controller, benchmark controllers (the "
               "shipped ones or one of your own) on held-out cases, rank them on a leaderboard, "
               "render an episode, and reproduce the paper's figures and the allowable train "
               "mass. Each command's --help gives its options and their defaults.")


class DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help that ends each option with its default, unless its text already names one or it
    has none to show (None, or a flag's False)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text.lower() or action.default is None or action.default is False:
            return text
        return super()._get_help_string(action)


class CommandParser(argparse.ArgumentParser):
    """A subcommand's parser: its help shows the defaults (:class:`DefaultsFormatter`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)


def version() -> str:
    """The installed package's version (importlib.metadata)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("minebrake")
    except PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="minebrake", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"minebrake {version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CommandParser)
    for name in COMMANDS:
        importlib.import_module(name).add_parser(sub)
    return parser


#: OSErrors that a user's path or file causes: exit 2 like other bad input (others exit 1)
USER_OS_ERRORS = (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
                  PermissionError)


def _prog(argv: list[str] | None) -> str:
    """``minebrake <command>`` for messages, from the raw arguments."""
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    return f"minebrake {words[0]}" if words and words[0] in _command_names() else "minebrake"


def _command_names() -> list[str]:
    return [name.rsplit(".", 1)[-1].removesuffix("_cmd") for name in COMMANDS] + ["tune-slip"]


def _os_message(exc: OSError) -> str:
    """One line; for a move (os.replace of a temp file), the target path."""
    path = exc.filename2 or exc.filename
    return f"{exc.strerror}: {path}" if exc.strerror and path else str(exc)


#: how long a Ctrl-C that lands where it cannot raise waits to be sent again, s
SIGINT_RETRY_S = 0.05


def _cannot_raise_in(frame: Any) -> bool:
    """Whether a KeyboardInterrupt raised in `frame` would be lost: CPython ignores exceptions
    in the import system's weakref callbacks (a module lock's) and in ctypes callbacks
    (llvmlite's, while numba compiles): it prints a traceback and the command runs on."""
    name = frame.f_code.co_filename
    return name.startswith("<frozen importlib") or f"{os.sep}llvmlite{os.sep}" in name


def on_sigint(signum: int, frame: Any) -> None:
    """Ctrl-C: KeyboardInterrupt, as Python's default handler raises it, except where it
    would be lost (:func:`_cannot_raise_in`): there the signal is sent again SIGINT_RETRY_S
    later, when the import or the compile has moved on."""
    if frame is not None and _cannot_raise_in(frame):
        retry = threading.Timer(SIGINT_RETRY_S, os.kill, (os.getpid(), signal.SIGINT))
        retry.daemon = True
        retry.start()
        return
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run one command; bad input exits 2 with one line, Ctrl-C exits 130 with one line."""
    prog = _prog(argv)
    old_handler = None  # Python's default handler, replaced by on_sigint while main runs
    if threading.current_thread() is threading.main_thread() \
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        old_handler = signal.signal(signal.SIGINT, on_sigint)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # for command_line(args)
        try:
            return int(args.func(args) or 0)
        except (ValueError, TypeError) as exc:  # bad input: a clear message, no traceback
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:  # a path the user gave, or the disk: one line, no traceback
            print(f"{prog}: error: {_os_message(exc)}", file=sys.stderr)
            return 2 if isinstance(exc, USER_OS_ERRORS) else 1
        except ModuleNotFoundError as exc:
            if exc.name not in RL_MODULES:
                raise
            print(f"{prog}: error: needs the RL stack ({exc.name} is missing): "
                  "pip install -e '.[rl]'", file=sys.stderr)
            return 2
    except KeyboardInterrupt as exc:  # Ctrl-C: `train` says where the model of its steps went
        detail = str(exc)
        print(f"{prog}: interrupted" + (f"; {detail}" if detail else ""), file=sys.stderr)
        # A Ctrl-C inside exec() of a string during an import (dataclasses, namedtuple) leaves
        # CPython's "unhandled KeyboardInterrupt" flag set, and under `python -m` the process
        # would then die by SIGINT instead of exiting 130; a string exec() clears the flag.
        exec("pass")  # noqa: S102
        return 130
    finally:
        if old_handler is not None:
            signal.signal(signal.SIGINT, old_handler)


if __name__ == "__main__":
    sys.exit(main())
