"""The SITL's profiles: how the vehicle core meets the outside world, one module or package each,
siblings like ArduPilot's SITL backends. Every profile offers:

    NAME                  "udp", "px4", ...
    HELP                  one line, for --help
    SELECTOR              the flag that picks it ("--px4"); None for the one default profile
    SENDS_SENSORS         optional, True where it sends sitl.sensors' readings (sensor faults act there)
    add_arguments(group)  its own options, in an argparse group of their own
    prepare(opts)         validates all its options (sitl.options.Options, the --tlog not yet
                          open) and returns its plan; raises OptionError with a one-line message;
                          opens no socket and starts no process
    run(core, plan)       serves the sitl.core.VehicleCore until sitl.server.Stop; the exit
                          status. Setting up, it may raise OptionError (a port it cannot bind:
                          common.sockets.bind)

The profiles are the modules and packages of this package that define NAME (found with pkgutil;
`common` holds what several share): adding one touches no other. At most one selector may be given,
and a profile's own options only with its selector (`--px4-port 5000` without `--px4` is a usage
error, not ignored).
"""
from __future__ import annotations

import argparse
import functools
import importlib
import pkgutil
from types import ModuleType


@functools.cache
def found() -> tuple[ModuleType, ...]:
    """Every profile, the default one first, then by name."""
    modules = [module for m in pkgutil.iter_modules(__path__)
               if hasattr(module := importlib.import_module(f"{__name__}.{m.name}"), "NAME")]
    defaults = [m for m in modules if m.SELECTOR is None]
    assert len(defaults) == 1, f"exactly one profile without a SELECTOR, not {[m.NAME for m in defaults]}"
    return tuple(sorted(modules, key=lambda m: (m.SELECTOR is not None, m.NAME)))


class _Recording:
    """An argparse group that notes, per option, its profile and default; the option itself is
    declared with no default (argparse.SUPPRESS), so that the parsed namespace says whether the
    command line gave it (`chosen` puts the defaults back)."""

    def __init__(self, group, profile: str, defaults: dict):
        self.group, self.profile, self.defaults = group, profile, defaults

    def add_argument(self, *names, **kwargs):
        action = self.group.add_argument(*names, **{**kwargs, "default": argparse.SUPPRESS})
        self.defaults[action.dest] = (self.profile, action.option_strings[0], kwargs.get("default"))
        return action


def add_arguments(parser: argparse.ArgumentParser, profiles=None) -> None:
    """The selectors (mutually exclusive; `args.profile` is the chosen NAME) and each profile's
    own group of options."""
    profiles = found() if profiles is None else profiles
    default = profiles[0]
    parser.set_defaults(profile=default.NAME, profile_options={})
    group = parser.add_argument_group("profiles", f"default: {default.NAME}, {default.HELP}")
    selectors = group.add_mutually_exclusive_group()
    for profile in profiles:
        title = f"{profile.NAME} profile"
        if profile.SELECTOR is not None:
            selectors.add_argument(profile.SELECTOR, dest="profile", action="store_const", const=profile.NAME,
                                   help=profile.HELP)
            title += f" (with {profile.SELECTOR})"
        profile.add_arguments(_Recording(parser.add_argument_group(title), profile.NAME,
                                         parser.get_default("profile_options")))

def chosen(args: argparse.Namespace, profiles=None) -> ModuleType:
    """The profile the parsed options select, its options' defaults filled in; ValueError (one
    line) for an option of another profile."""
    profiles = found() if profiles is None else profiles
    for dest, (owner, option, default) in args.profile_options.items():
        if hasattr(args, dest) and owner != args.profile:
            selector = next(p.SELECTOR for p in profiles if p.NAME == owner)
            if selector is None:
                chosen_selector = next(p.SELECTOR for p in profiles if p.NAME == args.profile)
                raise ValueError(f"{option} is an option of the {owner} profile: not with {chosen_selector}")
            raise ValueError(f"{option} is an option of the {owner} profile: give {selector} too")
        if not hasattr(args, dest):
            setattr(args, dest, default)
    return next(p for p in profiles if p.NAME == args.profile)

