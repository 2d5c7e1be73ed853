"""Loading a controller named on the command line, `module:Class` or `path/to/file.py:Class`, and
the parameters it believes (`--controller-params FILE.toml`, default the vehicle's)."""
from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

from vehicle import Params, load_params

DEFAULT = "gcs_scripts.control.geometric:GeometricController"


class LoadError(ValueError):
    """The controller cannot be found or built; the message says which part failed."""


def controller_class(spec: str):
    """The class that `spec` (`module:Class` or `file.py:Class`) names; LoadError otherwise."""
    where, sep, name = spec.rpartition(":")
    if not sep or not where or not name.isidentifier():
        raise LoadError(f"{spec!r} is not MODULE:CLASS or FILE.py:CLASS")
    try:
        if where.endswith(".py"):
            path = Path(where)
            if not path.is_file():
                raise LoadError(f"{spec!r}: no file {where}")
            module_spec = importlib.util.spec_from_file_location(path.stem, path)
            module = importlib.util.module_from_spec(module_spec)
            module_spec.loader.exec_module(module)
        else:
            module = importlib.import_module(where)
    except LoadError:
        raise
    except Exception as e:  # a user's module: any failure to import it is a usage error
        raise LoadError(f"{spec!r}: cannot import {where}: {type(e).__name__}: {e}") from None
    cls = getattr(module, name, None)
    if cls is None or not callable(getattr(cls, "update", None)) or not callable(getattr(cls, "reset", None)):
        raise LoadError(f"{spec!r}: {where} has no class {name} with reset() and update(t_s, state, reference)")
    return cls


def believed_params(path: str | Path | None, vehicle: Params) -> Params:
    """The controller's model: the file's (vehicle.load_params; initial state and wind left out,
    they are the mission's) or, without one, the vehicle's own."""
    return vehicle if path is None else load_params(path)
