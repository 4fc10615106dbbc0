# SPDX-License-Identifier: GPL-3.0-or-later
"""The planners, one module each; importing this package registers every one of them in
`search.planner.PLANNERS` by its name (a new module here is a new planner)."""

from importlib import import_module
from pkgutil import iter_modules

for _info in iter_modules(__path__):
    import_module(f"{__name__}.{_info.name}")
