"""Shell completion (argcomplete) of the values the suite knows: regimes, profiles, estimators, courses, dataset
names. :func:`attach` runs only when the shell asks for a completion (``_ARGCOMPLETE`` set), so building the parser
for an ordinary command imports nothing for it; each completer imports what it lists when called."""

from __future__ import annotations


def _regimes(prefix="", **_):
    from datasets.world import REGIMES

    return [n for n in REGIMES if n.startswith(prefix)]


def _profiles(prefix="", **_):
    from ..profiles import list_profiles

    return [n for n in list_profiles() if n.startswith(prefix)]


def _estimators(prefix="", **_):
    from ..registry import ESTIMATORS

    return [n for n in ESTIMATORS if n.startswith(prefix)]


def _datasets(prefix="", kind=None, **_):
    from datasets.catalog import CATALOG

    return [n for n, d in CATALOG.items() if n.startswith(prefix) and (kind is None or d.kind == kind)]


def _courses(prefix="", **kw):
    """Built-in courses, the catalogue's maps and course files (.json, .mat)."""
    import argcomplete

    from datasets.courses import BUILTIN_COURSES, PARAMETRISED_COURSES

    names = [*BUILTIN_COURSES, *(f"{k}:" for k in PARAMETRISED_COURSES), *_datasets(prefix, kind="course")]
    files = argcomplete.completers.FilesCompleter(allowednames=("json", "mat"))(prefix, **kw)
    return [n for n in names if n.startswith(prefix)] + list(files)


def _mrclam_data(prefix="", **kw):
    import argcomplete

    return _datasets(prefix, kind="mrclam") + list(argcomplete.completers.DirectoriesCompleter()(prefix, **kw))


#: option dest -> completer, for every verb that has it
BY_DEST = {"regime": _regimes, "profile": _profiles, "estimator": _estimators, "course": _courses,
           "data": _mrclam_data, "name": lambda prefix="", **kw: _datasets(prefix)}


def attach(parser) -> None:
    """Set ``completer`` on every action (of every sub-parser) whose value the suite can list."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                attach(sub)
        elif action.dest in BY_DEST and getattr(action, "completer", None) is None:
            action.completer = BY_DEST[action.dest]
