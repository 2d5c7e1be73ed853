"""`python -m gcs_scripts identify fly|fit|replay` (docs/identification.md).

    identify fly --out DIR [--connect ADDRESS] [--sysid N] [--params FILE.toml] [--believed FILE.toml]
                 [--wind] [--seconds S]
    identify fit LOG.tlog --mass KG --arm-length M --out params.toml [--frame plus|x] [--gravity G]
                 [--substeps N] [--base FILE.toml] [--figures DIR]
    identify replay LOG.tlog --params FILE.toml [--connect ADDRESS] [--sysid N]

Errors: one line on stderr; 2 for a bad command line, 1 for a log or flight that cannot give what
was asked (naming what cannot be identified and why).
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from vehicle import ParamError, Params, load_params

from ..arguments import integer
from . import dynamics, fit, log, report
from .excitation import DURATION_S, Excitation


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return v


def _params(text: str) -> Params:
    try:
        return load_params(text)
    except ParamError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _params_path(text: str) -> str:
    """A parameter file's path, checked to load."""
    _params(text)
    return text


def add_parser(sub, address_type, sysid_type) -> None:
    """The `identify` command and its three subcommands on the gcs_scripts parser."""
    p = sub.add_parser("identify", help="system identification: fly an excitation, fit a log, replay it")
    cmds = p.add_subparsers(dest="identify_command", required=True, metavar="fly|fit|replay")
    fly = cmds.add_parser("fly", help="the excitation flight through a SITL, recorded as DIR/excitation.tlog")
    fly.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder of excitation.tlog (required)")
    fly.add_argument("--params", metavar="FILE.toml", type=_params_path,
                     help="the vehicle of the SITL started here (--sitl's --params; default the paper's)")
    fly.add_argument("--believed", type=_params, default=None, metavar="FILE.toml",
                     help="the model the stabilising controller believes (default the paper's)")
    fly.add_argument("--wind", action="store_true", help="the paper's wind on (WIND_ENABLE 1)")
    fly.add_argument("--seconds", type=_positive, default=DURATION_S, help=f"duration (default {DURATION_S:g} s)")
    fitp = cmds.add_parser("fit", help="identify the model's parameters from a tlog; write a TOML for --params")
    fitp.add_argument("log", type=Path, metavar="LOG.tlog", help="the flight log (identify fly's excitation.tlog)")
    fitp.add_argument("--mass", type=_positive, required=True, metavar="KG", help="the weighed mass, kg")
    fitp.add_argument("--arm-length", type=_positive, required=True, metavar="M", help="centre to rotor axis, m")
    fitp.add_argument("--out", type=Path, required=True, metavar="params.toml", help="the identified parameters (required)")
    fitp.add_argument("--frame", choices=("plus", "x"), default="plus", help="rotor layout (default plus, the paper's)")
    fitp.add_argument("--gravity", type=_positive, default=Params().airframe.gravity_mps2, metavar="G",
                      help=f"gravity, m/s^2 (default {Params().airframe.gravity_mps2:g})")
    fitp.add_argument("--substeps", type=integer(1, 1000), default=1, metavar="N",
                      help="RK4 steps per frame of the SITL (SIM_DT / SIM_H), 1..1000 (default 1)")
    fitp.add_argument("--base", type=_params, default=None, metavar="FILE.toml",
                      help="the parameters not identified (Vmin, Vmax, Wmax, ...; default the paper's)")
    fitp.add_argument("--figures", type=Path, metavar="DIR", help="residual figures (default next to --out)")
    rep = cmds.add_parser("replay", help="fly a log's commands again on the vehicle of --params, compare positions")
    rep.add_argument("log", type=Path, metavar="LOG.tlog", help="the flight log whose commands are flown again")
    rep.add_argument("--params", required=True, metavar="FILE.toml", type=_params_path,
                     help="the vehicle to replay them on, e.g. identify fit's --out (required)")
    for q in (fly, rep):
        q.add_argument("--connect", metavar="ADDRESS", type=address_type,
                       help="a running SITL instead of one started here (udpout:HOST:PORT)")
        q.add_argument("--sysid", metavar="N", type=sysid_type,
                       help="the SITL's MAVLink system id, 1..255 (default: its first HEARTBEAT's)")
        q.add_argument("--keep-params", action="store_true",
                       help="with --connect: leave the INIT_* (and WIND_ENABLE) values the run set (default: "
                            "restore them at the end; stderr says which)")
    p.set_defaults(run=run)


def identify(path: Path, mass_kg: float, arm_length_m: float, frame: str = "plus", gravity_mps2: float = 9.81,
             substeps: int = 1):
    """(report.Identified, {fit name: Estimate}, fit.Pairs) of a log; LogError or IdentificationError
    naming what cannot be identified and why."""
    lg = log.read(str(path))
    fit.check_alignment(lg, lg.dt_s, substeps)
    pairs = fit.pairs(lg)
    geo = dynamics.geometry(frame)
    motor = fit.fit_motor(pairs, lg.dt_s, substeps)
    rotation = fit.fit_rotation(pairs, motor, geo, lg.dt_s, substeps)
    bad = fit.unidentifiable(motor) + fit.unidentifiable(rotation)
    if bad:
        raise fit.IdentificationError(f"{path}: cannot identify from this log: " + "; ".join(bad))
    thrust, accel = fit.fit_thrust(pairs, motor, rotation, geo, lg.dt_s, gravity_mps2, substeps)
    if bad := fit.unidentifiable(thrust):
        raise fit.IdentificationError(f"{path}: cannot identify from this log: " + "; ".join(bad))
    ident = report.physical(motor, rotation, thrust, accel, mass_kg, arm_length_m, pairs.t_s.size, lg.dt_s)
    return ident, {"motor": motor, "rotation": rotation, "thrust": thrust, "thrust_accel": accel}, pairs


def _fly(args) -> int:
    from ..client import LockstepClient, SitlProcess
    from .flight import RecordingClient, fly_excitation
    args.out.mkdir(parents=True, exist_ok=True)
    tlog = args.out / "excitation.tlog"
    with contextlib.ExitStack() as stack:
        if args.connect is None:       # the SITL started here records its own tlog
            extra = ["--tlog", str(tlog)] + (["--params", args.params] if args.params else [])
            client = LockstepClient(stack.enter_context(SitlProcess(extra_args=extra)).address, target_system=args.sysid)
        else:
            client = RecordingClient(args.connect, tlog, target_system=args.sysid)
        with client:
            client.connect()
            with _restoring(client, args):
                env = fly_excitation(client, args.believed or Params(), Excitation(duration_s=args.seconds), args.wind)
    print(f"identify fly: {args.seconds:g} s flown, max tilt {env['max_tilt_deg']:.1f} deg, altitude "
          f"{env['altitude_m'][0]:.3f}..{env['altitude_m'][1]:.3f} m; log {tlog}")
    return 0


def _fit(args) -> int:
    t0 = time.perf_counter()
    ident, estimates, pairs = identify(args.log, args.mass, args.arm_length, args.frame, args.gravity, args.substeps)
    params = report.params_of(ident, args.base or Params(), args.arm_length)
    report.write_toml(args.out, ident, params, str(args.log))
    elapsed = time.perf_counter() - t0
    fig_dir = args.figures or args.out.with_suffix("").parent / (args.out.stem + "_figures")
    paths = report.figures(fig_dir, estimates, pairs.t_s)
    print(report.table(ident))
    print(f"identify fit: {ident.frames} frames fitted in {elapsed:.2f} s; wrote {args.out} (load it with "
          f"python -m sitl --params {args.out}); figures {', '.join(map(str, paths))}")
    return 0


def _replay(args) -> int:
    from .flight import replay
    lg = log.read(str(args.log))
    from ..client import LockstepClient, SitlProcess
    with contextlib.ExitStack() as stack:
        address = args.connect or stack.enter_context(SitlProcess(extra_args=["--params", args.params])).address
        with LockstepClient(address, target_system=args.sysid) as client:
            client.connect()
            with _restoring(client, args):
                diff = replay(client, lg)
    print(f"identify replay: {diff['frames']} frames of {args.log} flown again on {args.params}; position "
          f"difference to the log: max {diff['max_1s_m']:.3g} m over the first 1 s, {diff['max_2s_m']:.3g} m over 2 s, "
          f"{diff['max_5s_m']:.3g} m over 5 s, {diff['max_m']:.3g} m over the whole segment")
    return 0


def _restoring(client, args):
    """With --connect: the parameters the run changes go back at its end unless --keep-params
    (gcs_scripts.shared_sitl); a SITL started here is stopped anyway."""
    if args.connect is None:
        return contextlib.nullcontext()
    from ..shared_sitl import restoring
    return restoring(client, args.keep_params)


def run(args) -> int:
    try:
        return {"fly": _fly, "fit": _fit, "replay": _replay}[args.identify_command](args)
    except log.LogError as e:             # a bad input file: exit status 2
        print(f"gcs_scripts: error: {e}", file=sys.stderr)
        return 2
    except fit.IdentificationError as e:  # a good log that cannot identify the model
        print(f"gcs_scripts: error: {e}", file=sys.stderr)
        return 1
