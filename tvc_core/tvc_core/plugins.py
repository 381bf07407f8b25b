"""Finding a user's control law by its name: an entry point or a ``module:Class`` spelling.

A package makes a law known by an entry point in the group :data:`ENTRY_POINT_GROUP`
(``tvc.controllers``), as ``tvc`` verbs are made known in ``tvc.verbs``::

    [options.entry_points]            # setup.cfg; or [project.entry-points."tvc.controllers"]
    tvc.controllers =
        mylaw = my_package.laws:MyLaw

and is then named ``mylaw`` wherever a controller is named. A law that is not installed is named
by where it is, ``my_package.laws:MyLaw`` (the module must be importable: on ``sys.path`` or
``PYTHONPATH``). :mod:`tvc_core.controllers` says what the class must be; this module only finds
it, and the parameter sections of the laws found, for :mod:`tvc_core.params` to read.

Nothing here imports the rest of tvc_core: the parameters and the controllers both use it.
"""

from __future__ import annotations

import importlib
from importlib import metadata

from .errors import UserError

__all__ = ['ENTRY_POINT_GROUP', 'LawError', 'installed', 'load_class', 'sections',
           'is_spelled_out']

ENTRY_POINT_GROUP = 'tvc.controllers'


class LawError(UserError, ValueError):
    """A controller's name that does not give a usable law (one line that says why)."""


_LOADED: dict[str, type] = {}        # every law class found so far, by the name it was asked by


def installed() -> dict[str, metadata.EntryPoint]:
    """The laws installed as entry points, by name (the first of a name wins, as pip would
    leave only one distribution of a name)."""
    out: dict[str, metadata.EntryPoint] = {}
    for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        out.setdefault(ep.name, ep)
    return out


def is_spelled_out(name: str) -> bool:
    """Whether ``name`` is a ``module:Class`` spelling rather than an installed name."""
    return ':' in name


def load_class(name: str) -> type:
    """The class an entry point ``name`` or a ``module:Class`` spelling names, imported;
    LawError (one line) when it does not import or names no class."""
    if name in _LOADED:
        return _LOADED[name]
    if is_spelled_out(name):
        module_name, _, attr = name.partition(':')
        if not module_name or not attr:
            raise LawError(f'controller {name!r}: expected module:Class')
        where = module_name
        try:
            obj = importlib.import_module(module_name)
            for part in attr.split('.'):
                obj = getattr(obj, part)
        except ImportError as exc:
            raise LawError(f'controller {name!r}: module {module_name!r} does not import: '
                           f'{_one_line(exc)}') from None
        except AttributeError:
            raise LawError(f'controller {name!r}: module {module_name!r} has no {attr!r}') \
                from None
        except Exception as exc:  # noqa: BLE001 - whatever the user's module raises on import
            raise LawError(f'controller {name!r}: importing {module_name!r} failed: '
                           f'{type(exc).__name__}: {_one_line(exc)}') from None
    else:
        ep = installed().get(name)
        if ep is None:
            return None                    # not a plug-in: the caller says what is known
        where = f'entry point {ep.value!r}'
        try:
            obj = ep.load()
        except Exception as exc:  # noqa: BLE001 - a broken package must not end in a traceback
            raise LawError(f'controller {name!r}: {where} does not import: '
                           f'{type(exc).__name__}: {_one_line(exc)}') from None
    if not isinstance(obj, type):
        raise LawError(f'controller {name!r}: {where} names {type(obj).__name__} '
                       f'{getattr(obj, "__name__", "")!s}, not a class'.rstrip())
    _LOADED[name] = obj
    return obj


def sections() -> dict[str, type]:
    """``{section: Params class}`` of every law found: those installed and those loaded by a
    ``module:Class`` name so far (a parameter file may set the section of any of them)."""
    out: dict[str, type] = {}
    for name in installed():
        try:
            cls = load_class(name)
        except LawError:
            continue                 # refused when it is named; it declares no section here
        _add_section(out, cls)
    for cls in list(_LOADED.values()):
        _add_section(out, cls)
    return out


def _add_section(out: dict, cls: type) -> None:
    section = getattr(cls, 'params_section', None)
    params = getattr(cls, 'Params', None)
    if isinstance(section, str) and section and isinstance(params, type):
        out.setdefault(section, params)


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split()) or type(exc).__name__
