"""Objects named `"package.module:attribute"`: a scenario's own policy (`policy = "my_policies:Margin"`).

`load_object(name)` imports the module and returns the attribute, cached per name; a name that is
not of that form, a module that cannot be imported or an attribute it lacks is a `ValueError` saying
which and what to do (the scenario validator turns it into the `policy: …` problem). The module must
be importable where the episodes run: installed, or on `sys.path` / `PYTHONPATH` (a sweep's spawned
worker processes and local Dask cluster inherit the parent's `sys.path`; a remote cluster's workers need it
installed).
"""

from __future__ import annotations

import importlib
import re
from typing import Any

__all__ = ["is_plugin_name", "load_object"]

_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
_CACHE: dict[str, Any] = {}


def is_plugin_name(name: object) -> bool:
    """Whether `name` is meant as `module:attribute` (a string with a colon), well formed or not."""
    return isinstance(name, str) and ":" in name


def load_object(name: str) -> Any:
    """The object `module:attribute` names (`attribute` may be dotted: `module:Class.factory`).

    Raises:
        ValueError: the name is not `module:attribute`, the module is missing or fails to import,
            or it has no such attribute.
    """
    if name in _CACHE:
        return _CACHE[name]
    if not _NAME.match(name):
        raise ValueError("expected package.module:Factory (dotted Python names, one colon)")
    module_name, _, attr = name.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name and module_name.startswith(err.name):
            raise ValueError(f"no module {module_name!r}; install it or put its folder on PYTHONPATH") from None
        raise ValueError(f"importing {module_name} failed: {err}") from None
    except Exception as err:  # the module's own code failed: say so in one line
        raise ValueError(f"importing {module_name} failed: {type(err).__name__}: {err}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"module {module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    _CACHE[name] = obj
    return obj
