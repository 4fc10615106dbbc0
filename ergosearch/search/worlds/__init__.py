# SPDX-License-Identifier: GPL-3.0-or-later
"""The worlds, one module each; importing this package registers every one of them in
`search.world.WORLDS` by its name (a new module here is a new world)."""

from importlib import import_module
from pkgutil import iter_modules

for _info in iter_modules(__path__):
    import_module(f"{__name__}.{_info.name}")
