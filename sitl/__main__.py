"""`python -m sitl` / `quadsitl`: the quadrotor SITL (docs/sitl.md).

In this order: every option is checked, the chosen profile's too (sitl.options, sitl.profiles);
the telemetry starts (sitl.telemetry: the Zenoh publisher process, or nothing with --no-zenoh);
the vehicle core is built and handed to the profile's run(core, plan), which opens its sockets
and serves. A bad option or a port in use is one line `quadsitl: error: ...` and exit status 2,
with nothing left running. `--instance N` moves every port the process opens by N (sitl.options),
so that several SITLs share a machine.

The first SIGINT or SIGTERM ends the serving; from then on both are ignored, so that the
shutdown (telemetry, tlog, sockets) always finishes and the exit status is 0.
"""
from __future__ import annotations

import logging
import signal
import sys

from wire import params as wire_params

from . import faults as faults_mod
from . import telemetry as telemetry_mod
from .core import VehicleCore
from .options import OptionError, build_parser, parse
from .server import Stop

log = logging.getLogger("sitl")
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _fail(message: str) -> int:
    print(f"quadsitl: error: {message}", file=sys.stderr)
    return 2


def _dump_params(opts) -> int:
    """--dump-params FILE: the parameters as a file of its suffix's form (wire.params), then exit."""
    if opts.tlog:
        opts.tlog.close()
    target = opts.args.dump_params
    text = wire_params.dump_text(opts.params, "-.toml" if target == "-" else target)
    if target == "-":
        sys.stdout.write(text)
        return 0
    try:
        with open(target, "w", encoding="utf-8") as f:
            f.write(text)
    except OSError as e:
        return _fail(f"--dump-params {target}: cannot write: {e.strerror}")
    return 0


def _ignore_signals() -> None:
    for signum in SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def _on_signal(signum, frame):
    _ignore_signals()
    raise Stop()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    telemetry_mod.add_arguments(parser)
    faults_mod.add_arguments(parser)
    try:
        faults_mod.check_lines(parser, argv)   # before parse opens the --tlog: a bad line changes nothing
    except ValueError as e:
        return _fail(str(e))
    try:
        opts = parse(parser, argv)
    except OptionError as e:
        return _fail(str(e))
    try:
        fault_specs = faults_mod.specs_from_args(opts.args, opts.params, getattr(opts.profile, "SENDS_SENSORS", False))
    except ValueError as e:   # a bad --fault or --fault-file: nothing started
        if opts.tlog:
            opts.tlog.close()
        return _fail(str(e))
    if opts.args.dump_params:
        return _dump_params(opts)
    logging.basicConfig(level=opts.log_level.upper(), format="quadsitl %(levelname)s: %(message)s")
    for signum in SIGNALS:
        signal.signal(signum, _on_signal)
    telemetry = core = None
    try:
        telemetry = telemetry_mod.from_args(opts.args, opts.sysid, opts.instance)
        core = VehicleCore(opts.params, opts.home, opts.sysid, telemetry)
        core.faults.configure(fault_specs)
        return opts.profile.run(core, opts.plan)
    except Stop:
        return 0
    except OptionError as e:
        return _fail(str(e))
    finally:
        _ignore_signals()
        if core is not None and core.drops:
            log.warning("dropped: %s", ", ".join(f"{k} {v}" for k, v in sorted(core.drops.items())))
        if telemetry is not None:
            telemetry.close()
        if opts.tlog:
            opts.tlog.close()


if __name__ == "__main__":
    sys.exit(main())
