"""`python -m gcs_scripts swarm circle|line --fleet N`: the paper's circle or line flown closed loop
by N members at once (docs/swarm.md): on SITLs started here (`--sitl fleet`: one `python -m sitl
--fleet FILE` process; `--sitl separate`: one process per member), or on a running fleet
(`--connect`). Prints each member's errors and the minimum
separation; writes OUT/swarm_NAME_CASE.png, _members.csv and _metrics.json."""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from wire import params as wire_params
from wire.fleet import DEFAULT_SPACING_M

from ..arguments import integer, number
from ..client import parse_address
from ..control import loader
from . import flight as swarm_flight
from . import report
from .formation import SCENARIOS, formation
from .groups import PIPELINE_FROM_MEMBERS, GroupedLink, default_groups
from .sitls import BASE_PORT, FleetSitl, SeparateSitls

MODES = {"fleet": FleetSitl, "separate": SeparateSitls}
MAX_INSTANCE = {"fleet": 999, "separate": 99}
"""The instances members K..K+N-1 may take: a fleet's members (docs/fleet.md), `python -m sitl --instance`."""
MAX_MEMBERS = 1000
"""A fleet's members at most (docs/fleet.md)."""
TIMEOUT_PER_MEMBER_S = 2e-3
"""A member's command is sent again after max(0.5 s, this times N) without any answer: a large
fleet's one world tick takes longer than a small one's."""
SEED_RANGE = (int(wire_params.BY_NAME["WIND_SEED"].lo), int(wire_params.BY_NAME["WIND_SEED"].hi))


def add_parser(sub, address_type) -> None:
    p = sub.add_parser("swarm", help="the circle or the line flown closed loop by N members at once (docs/swarm.md)")
    p.add_argument("scenario", choices=SCENARIOS, help="circle: N members phase-shifted by 2 pi i / N on the "
                   "paper's circle; line: N members abreast on the paper's line")
    p.add_argument("--fleet", type=integer(1, MAX_MEMBERS), required=True, metavar="N",
                   help=f"members, 1..{MAX_MEMBERS}")
    p.add_argument("--sitl", choices=tuple(MODES), help="the SITLs started here: fleet, one `python -m sitl --fleet "
                   "FILE` process serving every member (the default), or separate, one `python -m sitl "
                   "--instance K+i` per member; not with --connect")
    p.add_argument("--connect", type=address_type, metavar="ADDRESS",
                   help="a running fleet instead: its first member's address (udp:HOST:PORT); member i at PORT + i")
    p.add_argument("--instance", type=integer(0, MAX_INSTANCE["fleet"]), default=0, metavar="K",
                   help="the first member's instance of the SITLs started here: member i on udp:127.0.0.1:"
                        f"{BASE_PORT}+K+i, system id K+i+1 (default 0)")
    p.add_argument("--spacing", type=number(0.0, 1e4, lo_open=True), default=DEFAULT_SPACING_M, metavar="M",
                   help=f"line: distance between neighbours abreast, m (default {DEFAULT_SPACING_M:g})")
    p.add_argument("--radius", type=number(0.0, 1e3, lo_open=True), metavar="M",
                   help="circle: its radius, m (default the paper's 0.8)")
    p.add_argument("--wind", action="store_true", help="fly in the paper's wind (Table 6), member i with "
                   "WIND_SEED = seed + i")
    p.add_argument("--seed", type=integer(*SEED_RANGE), default=0, metavar="N",
                   help=f"wind seed of member 0, {SEED_RANGE[0]}..{SEED_RANGE[1]} (default 0)")
    p.add_argument("--frames", type=integer(1), metavar="N", help="fly only the first N >= 1 frames (quick checks)")
    p.add_argument("--groups", type=integer(1, MAX_MEMBERS), metavar="G",
                   help="drive the members in G groups, pipelined with the SITL (1..N; default "
                        f"{default_groups(PIPELINE_FROM_MEMBERS)} from {PIPELINE_FROM_MEMBERS} members on, 1 below)")
    p.add_argument("--keep-params", action="store_true",
                   help="with --connect: leave the parameters the run set (default: restore them at the end)")
    p.add_argument("--out", type=Path, default=Path("out"), metavar="DIR", help="output folder (default out/)")
    p.set_defaults(run=cmd_swarm, check=check)


def check(parser: argparse.ArgumentParser, args) -> None:
    """What the option types alone cannot refuse: combinations."""
    if args.connect and args.sitl:
        parser.error("--sitl starts SITLs here: it cannot go with --connect")
    if args.spacing != DEFAULT_SPACING_M and args.scenario != "line":
        parser.error("--spacing is the line's formation: the circle's members are spaced by the circle (--radius)")
    if args.radius is not None and args.scenario != "circle":
        parser.error("--radius is the circle's")
    if args.groups is not None and args.groups > args.fleet:
        parser.error(f"--groups {args.groups} of --fleet {args.fleet}: at most one group per member")
    mode = args.sitl or "fleet"
    if not args.connect and args.instance + args.fleet - 1 > MAX_INSTANCE[mode]:
        parser.error(f"--fleet {args.fleet} from --instance {args.instance}: the {mode} members take instances "
                     f"{args.instance}..{args.instance + args.fleet - 1}, beyond {MAX_INSTANCE[mode]}")


def _addresses(args, stack: contextlib.ExitStack, offsets_ne_m) -> list[tuple[str, int]]:
    if args.connect:
        host, port = parse_address(args.connect)
        if port + args.fleet - 1 > 65535:
            raise ValueError(f"--connect {args.connect} with --fleet {args.fleet}: ports beyond 65535")
        return [(host, port + i) for i in range(args.fleet)]
    return stack.enter_context(MODES[args.sitl or "fleet"](args.instance, offsets_ne_m)).addresses


def cmd_swarm(args) -> int:
    f = formation(args.scenario, args.fleet, args.spacing, args.radius)
    case = "wind" if args.wind else "no_wind"
    changed: dict = {}
    with contextlib.ExitStack() as stack:
        link = stack.enter_context(GroupedLink(_addresses(args, stack, f.offsets_ne_m), args.groups,
                                               timeout_s=max(0.5, TIMEOUT_PER_MEMBER_S * args.fleet)))
        if args.connect and not args.keep_params:
            stack.callback(_restore, link, changed)
        with tqdm(desc=f"swarm {args.scenario}", unit="frame", leave=False, file=sys.stderr, disable=None) as bar:
            flown = swarm_flight.fly(f, link, loader.controller_class(loader.DEFAULT), args.wind, args.seed,
                                     args.frames, changed, progress=bar.update)
    errors = report.member_errors(flown)
    frames, sep, stride = report.separation(flown.pos_world_enu_m)
    title = f"{args.scenario} swarm of {args.fleet}, {case.replace('_', ' ')}"
    stem = args.out / f"swarm_{args.scenario}_{case}"
    fig = report.figure(Path(f"{stem}.png"), title, flown, frames, sep)
    report.write_csv(Path(f"{stem}_members.csv"), errors, flown.offsets_ne_m)
    n_frames = len(flown.t_s) - 1
    metrics = {"scenario": args.scenario, "members": args.fleet, "groups": len(link.links), "wind": args.wind,
               "seed": args.seed, "frames": n_frames, "rms_m": errors["rms_m"].tolist(), "max_m": errors["max_m"].tolist(),
               "min_separation_m": float(sep.min()) if args.fleet > 1 else None, "separation_stride": stride,
               "wall_s": flown.wall_s, "client_cpu_s": flown.cpu_s, "real_time_factor": flown.real_time_factor,
               "datagrams_resent": link.resent, "datagrams_rejected": link.rejected,
               "datagrams_foreign": link.foreign, "error": flown.error}
    Path(f"{stem}_metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(report.table(title, errors, float(np.min(sep)), stride))
    print(f"{n_frames} frames of {args.fleet} members ({len(link.links)} group{'s' * (len(link.links) > 1)}) in "
          f"{flown.wall_s:.2f} s: {flown.real_time_factor:.2f}x real time, the client's CPU {flown.cpu_s:.2f} s")
    if link.resent or link.rejected or link.foreign:
        print(f"datagrams: {link.resent} sent again, {link.rejected} not a whole bundle of the awaited time, "
              f"{link.foreign} from no member's address (passed by)")
    print(f"files: {fig}, {stem}_members.csv, {stem}_metrics.json")
    if flown.error:
        raise ValueError(flown.error)
    return 0


def _restore(link: GroupedLink, changed: dict) -> None:
    """Give a shared fleet back the parameters the run changed (on success, error or Ctrl-C)."""
    if changed:
        link.set_params(changed)
        print(f"gcs_scripts: restored {', '.join(changed)} on the {link.n} members", file=sys.stderr)
