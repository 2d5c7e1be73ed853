"""Every entry point reads alike (wire.cli): `--version`, and a refusal is one line
`NAME: error: ...` with exit status 2."""
from __future__ import annotations

import importlib
import signal

import pytest

from wire.cli import version

PROGRAMS = {"sitl.__main__": "quadsitl", "sitl.watch": "quadsitl.watch", "sitl.view.__main__": "quadsitl.view",
            "gcs_scripts.__main__": "gcs_scripts", "sitl.profiles.px4.flight_check": "quadsitl.px4_flight_check",
            "sitl.profiles.ardupilot.flight_check": "quadsitl.ardupilot_flight_check",
            "sitl.profiles.px4.params_file": "quadsitl.px4_params_file",
            "sitl.profiles.px4.load_params": "quadsitl.px4_load_params",
            "sitl.profiles.ardupilot.params_file": "quadsitl.ardupilot_params_file",
            "gcs_scripts.physics_scenarios": "gcs_scripts"}


def _main(module: str, argv: list[str]) -> int:
    """The program's main(argv) in this process; the signal dispositions and mask it sets for its
    own process (quadsitl ignores SIGINT and SIGTERM once it has shut down) are given back, so
    that processes the later tests start do not inherit them."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    try:
        return importlib.import_module(module).main(argv)
    except SystemExit as e:
        return e.code
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


@pytest.mark.parametrize("module", PROGRAMS)
def test_version(capsys, module):
    assert _main(module, ["--version"]) == 0
    assert capsys.readouterr().out == f"{PROGRAMS[module]} {version()}\n"


@pytest.mark.parametrize("module", PROGRAMS)
def test_an_unknown_option_is_one_line_with_the_programs_name(capsys, module):
    assert _main(module, ["--no-such-option"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{PROGRAMS[module]}: error: "), err
