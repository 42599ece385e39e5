"""Controllers of the user's own: the policy spec ``package.module:attr`` (docs/controllers.md).

``attr`` is a class or a factory function of ``package.module``; called with no arguments it
returns a controller with the shipped baselines' protocol (`agents.base`): ``predict``, and
optionally ``reset``, ``bind``, ``env_kwargs``, ``name`` and ``privileged``. The module is
imported from ``sys.path``, to which the current folder is appended, so a file
``my_controller.py`` in the folder a command runs from is found as ``my_controller``. The
spec string is what travels to worker processes: a process pool's workers start with this
process's sys.path and folder, and the tasks also carry the folders the controllers' modules
came from (`agents.loading.import_roots`, :func:`add_import_roots`) for workers that do not
(Ray's).

A controller reports under its ``name`` attribute, else under its spec. It is *privileged*
(labelled so on the leaderboard) when its ``privileged`` attribute is true (it reads the
simulator through ``bind(env)``) or when it reads the privileged ``full`` observation, the
env's default: a deployable controller sets ``env_kwargs = {"observation": "sensors"}``.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

#: ``package.module:attr`` (dotted names of Python identifiers on both sides)
SPEC_RE = re.compile(r"^(?P<module>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)"
                     r":(?P<attr>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)$")
#: the env's observation mode when a controller's env_kwargs name none (envs.config.EnvConfig)
DEFAULT_OBSERVATION = "full"
DOC = "docs/controllers.md"


@dataclass(frozen=True)
class ControllerInfo:
    """What a spec's controller reports as: its label, the observation it reads, whether it
    is privileged, and the folder its module was imported from (None: not a file's)."""

    spec: str
    label: str
    observation: str
    privileged: bool
    root: str | None


def is_custom_spec(text: str) -> bool:
    """Whether `text` has the form ``package.module:attr``."""
    return bool(SPEC_RE.match(text))


def _add_cwd() -> None:
    """The current folder on sys.path, after the installed packages (`python -m` puts it
    first; the `minebrake` script does not put it there at all)."""
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)


def add_import_roots(roots: Iterable[str | None]) -> None:
    """Append each folder of `roots` to sys.path unless it is there (a worker process calls
    this before it loads a controller by spec)."""
    for root in roots:
        if root and root not in sys.path:
            sys.path.append(root)


def _module_root(module: Any, name: str) -> str | None:
    """The sys.path folder that module `name` was imported from (None: no file)."""
    file = getattr(module, "__file__", None)
    if not file:
        return None
    p = Path(os.path.abspath(file)).parent
    if Path(file).name.startswith("__init__."):
        p = p.parent
    for _ in range(name.count(".")):
        p = p.parent
    return str(p)


def import_target(spec: str) -> tuple[Any, str | None]:
    """The object ``attr`` of ``package.module`` that `spec` names, and the folder the module
    came from; a ValueError naming the spec when the module or the attribute is missing or
    the import fails."""
    m = SPEC_RE.match(spec)
    if m is None:
        raise ValueError(f"bad policy spec {spec!r}: use package.module:attr ({DOC})")
    module, attr = m.group("module"), m.group("attr")
    _add_cwd()
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and (module == exc.name or module.startswith(exc.name + ".")):
            hint = (f"; write the module name without .py: {module.removesuffix('.py')}:{attr}"
                    if module.endswith(".py") else "")
            raise ValueError(f"policy {spec!r}: no module named {exc.name!r} on the import path "
                             f"(the current folder {os.getcwd()} and sys.path; {DOC}){hint}"
                             ) from None
        raise ValueError(f"policy {spec!r}: importing {module!r} failed: {exc}") from exc
    except Exception as exc:  # the user's module raised on import: say which and why
        raise ValueError(f"policy {spec!r}: importing {module!r} raised "
                         f"{type(exc).__name__}: {exc}") from exc
    obj: Any = mod
    for part in attr.split("."):
        if not hasattr(obj, part):
            where = getattr(mod, "__file__", None) or module
            raise ValueError(f"policy {spec!r}: module {module!r} ({where}) has no attribute "
                             f"{attr!r}")
        obj = getattr(obj, part)
    return obj, _module_root(mod, module)


def check_controller(obj: Any, what: str) -> Any:
    """`obj` if it has the controller protocol, else a ValueError that starts with `what`:
    a callable ``predict``; ``reset`` and ``bind`` callable if present; ``env_kwargs`` a
    mapping with string keys; ``name`` a non-empty string and ``privileged`` a bool if set."""
    if not callable(getattr(obj, "predict", None)):
        raise ValueError(f"{what}: {type(obj).__name__} object has no predict(observation, "
                         f"state=None, episode_start=None, deterministic=True) method ({DOC})")
    for method in ("reset", "bind"):
        if hasattr(obj, method) and not callable(getattr(obj, method)):
            raise ValueError(f"{what}: its {method} is not a method")
    kw = getattr(obj, "env_kwargs", None)
    if kw is not None and not (isinstance(kw, Mapping) and all(isinstance(k, str) for k in kw)):
        raise ValueError(f"{what}: env_kwargs must be a dict of env settings, got {kw!r}")
    name = getattr(obj, "name", None)
    if name is not None and not (isinstance(name, str) and name.strip()):
        raise ValueError(f"{what}: name must be a non-empty string, got {name!r}")
    priv = getattr(obj, "privileged", False)
    if not isinstance(priv, bool):
        raise ValueError(f"{what}: privileged must be True or False, got {priv!r}")
    return obj


def build(spec: str) -> Any:
    """A new controller from the class or factory that `spec` names, checked
    (:func:`check_controller`); ValueError naming the spec for anything wrong."""
    factory, _ = import_target(spec)
    if not callable(factory):
        raise ValueError(f"policy {spec!r}: {spec.split(':', 1)[1]} is a "
                         f"{type(factory).__name__}, not a class or a factory function ({DOC})")
    try:
        obj = factory()
    except Exception as exc:
        raise ValueError(f"policy {spec!r}: calling {spec.split(':', 1)[1]}() raised "
                         f"{type(exc).__name__}: {exc}") from exc
    return check_controller(obj, f"policy {spec!r}")


def observation_of(obj: Any) -> str:
    """The observation mode a controller asks for (its env_kwargs), else the env's default."""
    kw = getattr(obj, "env_kwargs", None) or {}
    return str(kw.get("observation", DEFAULT_OBSERVATION))


def is_privileged(obj: Any) -> bool:
    """A controller that reads the simulator (``privileged``) or the ``full`` observation."""
    return bool(getattr(obj, "privileged", False)) or observation_of(obj) == "full"


def object_label(obj: Any) -> str:
    """The name a controller object reports under: its ``name``, else its class as
    ``module:qualname``."""
    name = getattr(obj, "name", None)
    if isinstance(name, str) and name.strip():
        return name
    cls = type(obj)
    return f"{cls.__module__}:{cls.__qualname__}"


def object_root(obj: Any) -> str | None:
    """The sys.path folder of the module that defines `obj`'s class (None: no file, or
    ``__main__``, which worker processes import themselves)."""
    name = type(obj).__module__
    mod = sys.modules.get(name)
    return None if mod is None or name == "__main__" else _module_root(mod, name)


_INFO: dict[str, ControllerInfo] = {}  # spec -> info, per process


def inspect(spec: str) -> ControllerInfo:
    """The label, observation, privilege and import folder of `spec`'s controller (a probe
    built once per process and spec)."""
    if spec not in _INFO:
        obj = build(spec)
        _, root = import_target(spec)
        label = getattr(obj, "name", None) or spec
        _INFO[spec] = ControllerInfo(spec, str(label), observation_of(obj), is_privileged(obj),
                                     root)
    return _INFO[spec]
