"""`python -m sitl` / `quadsitl`: the quadrotor SITL (docs/sitl.md).

In this order: every option is checked, the chosen profile's too (sitl.options, sitl.profiles);
the telemetry starts (sitl.telemetry: the Zenoh publisher process, or nothing with --no-zenoh);
the vehicle core is built and handed to the profile's run(core, plan), which opens its sockets
and serves. A bad option or a port in use is one line `quadsitl: error: ...` and exit status 2,
with nothing left running. `--instance N` moves every port the process opens by N (sitl.options),
so that several SITLs share a machine.

The first SIGINT or SIGTERM ends the serving; from then on both are ignored, so that the
shutdown (telemetry, tlog, sockets) always finishes and the exit status is 0. The handlers stay
installed (Python functions, never SIG_IGN: a signal already pending when the disposition changed
would print "Signal N ignored due to race condition"), and no loop sleeps longer than
sitl.datagrams.MAX_WAIT_S, so any sequence of signals ends the process within a second.
"""
from __future__ import annotations

import logging
import signal
import sys

from . import telemetry as telemetry_mod
from .core import VehicleCore
from .options import OptionError, build_parser, parse
from .server import Stop

log = logging.getLogger("sitl")
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _fail(message: str) -> int:
    print(f"quadsitl: error: {message}", file=sys.stderr)
    return 2


class _Signals:
    """SIGINT and SIGTERM: the first one raises Stop, later ones do nothing."""

    def __init__(self):
        self.stopping = False
        for signum in SIGNALS:
            signal.signal(signum, self._on_signal)

    def stop_raising(self) -> None:
        self.stopping = True

    def _on_signal(self, signum, frame):
        if not self.stopping:
            self.stopping = True
            raise Stop()


def main(argv: list[str] | None = None) -> int:
    signals = _Signals()
    try:
        return _main(argv, signals)
    except Stop:   # a signal while the options were parsed
        return 0


def _main(argv: list[str] | None, signals: _Signals) -> int:
    parser = build_parser()
    telemetry_mod.add_arguments(parser)
    try:
        opts = parse(parser, argv)
    except OptionError as e:
        return _fail(str(e))
    logging.basicConfig(level=opts.log_level.upper(), format="quadsitl %(levelname)s: %(message)s")
    telemetry = core = None
    try:
        telemetry = telemetry_mod.from_args(opts.args, opts.sysid, opts.instance)
        core = VehicleCore(opts.params, opts.home, opts.sysid, telemetry)
        return opts.profile.run(core, opts.plan)
    except Stop:
        return 0
    except OptionError as e:
        return _fail(str(e))
    finally:
        signals.stop_raising()
        if core is not None and core.drops:
            log.warning("dropped: %s", ", ".join(f"{k} {v}" for k, v in sorted(core.drops.items())))
        if telemetry is not None:
            telemetry.close()
        if opts.tlog:
            opts.tlog.close()


if __name__ == "__main__":
    sys.exit(main())
