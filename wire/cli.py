"""What every command line of the project shares, so that they read alike: `--version`, and a
refusal is one line `NAME: error: MESSAGE` on stderr with exit status 2 (argparse's own usage
errors included, followed by where the help is), NAME being the program's short name:

    quadsitl (python -m sitl), quadsitl.watch, quadsitl.view, gcs_scripts (and its
    gcs_scripts.physics_scenarios), quadsitl.px4_flight_check, quadsitl.ardupilot_flight_check,
    quadsitl.px4_params_file, quadsitl.px4_load_params, quadsitl.ardupilot_params_file

A run that fails later prints the same `NAME: error: ...` line (the exit status is the program's:
1 for a failed run, 2 for a port in use).
"""
from __future__ import annotations

import argparse
import importlib.metadata
import sys


def version() -> str:
    """The installed quadsitl's version ("unknown" for a tree that is not installed)."""
    try:
        return importlib.metadata.version("quadsitl")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def fail(name: str, message: str, status: int = 2) -> int:
    """Print `NAME: error: MESSAGE` on stderr; returns status, for `return fail(...)`."""
    print(f"{name}: error: {message}", file=sys.stderr)
    return status


class Parser(argparse.ArgumentParser):
    """An ArgumentParser with --version whose usage errors are one line `NAME: error: ...
    (see PROG --help)` and exit status 2; subcommands' parsers are of the same kind."""

    def __init__(self, *args, name: str, **kwargs):
        super().__init__(*args, **kwargs)
        self.name = name
        self.add_argument("--version", action="version", version=f"{name} {version()}")

    def error(self, message: str):
        fail(self.name, f"{message} (see {self.prog} --help)")
        self.exit(2)

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("parser_class", lambda **kw: _Subparser(name=self.name, **kw))
        return super().add_subparsers(**kwargs)


class _Subparser(Parser):
    """A subcommand's parser: the program's --version is on the program, not repeated here."""

    def __init__(self, *args, name: str, **kwargs):
        argparse.ArgumentParser.__init__(self, *args, **kwargs)
        self.name = name
