"""Lazy re-exports for subpackages whose modules are costly to import.

As scientific-python's ``lazy_loader`` (SPEC 0001): the package lists which private module
holds each public name, and a name is imported on first access only.
"""

from __future__ import annotations

import importlib

__all__ = ["attach"]


def attach(package: str, where: dict[str, str], names: list[str]):
    """``(__getattr__, __dir__)`` of ``package`` loading ``where[name]`` (a submodule) lazily.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    where : dict
        Public name -> private submodule (relative, e.g. ``"_model"``) that defines it.
    names : list of str
        The package's ``__all__``; every name must be in ``where``.
    """
    missing = sorted(set(names) - set(where))
    if missing:
        raise ValueError(f"{package}: no module given for {missing}")

    def __getattr__(name: str):
        mod = where.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{mod}"), name)
        vars(importlib.import_module(package))[name] = value  # cache: next access is direct
        return value

    def __dir__():
        return sorted(set(vars(importlib.import_module(package))) | set(names))

    return __getattr__, __dir__
