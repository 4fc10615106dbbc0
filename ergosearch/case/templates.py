# SPDX-License-Identifier: GPL-3.0-or-later
"""The templates a case is made from (`templates/<name>/template.yaml` and its data files).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ergosearch.case import yamlstrict
from ergosearch.domain.terms import SettingsError

__all__ = ["TEMPLATES", "template_dir", "template_settings", "shipped_flow", "SHIPPED_FLOW", "SHIPPED_FLOW_NOTE"]


TEMPLATES = ("cavity", "unije")


def template_dir(name: str) -> Path:
    """The folder of a template, from the installed package or from the source checkout."""
    if name not in TEMPLATES:
        raise SettingsError(f"unknown template {name!r} (available: {', '.join(TEMPLATES)})")
    packaged = Path(str(resources.files("ergosearch"))) / "templates" / name
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "templates" / name


def template_settings(name: str) -> dict:
    """The raw (unvalidated) set-up mapping of a template."""
    path = template_dir(name) / "template.yaml"
    try:
        return yamlstrict.load_file(path) or {}
    except OSError as exc:
        raise SettingsError(f"{path}: template cannot be read ({exc})") from None


SHIPPED_FLOW = "simplefoam_U.npz"          # a flow computed by real OpenFOAM, beside its template.yaml
SHIPPED_FLOW_NOTE = "simplefoam_U.SOURCE.md"


def shipped_flow(folder: Path) -> dict:
    """The flow shipped in a template folder (`SHIPPED_FLOW`): u (K,2) m/s on the cells i, j (K,) of
    the lattice x0, y0, h (m), nx, ny. SettingsError if the template has none."""
    path = Path(folder) / SHIPPED_FLOW
    if not path.is_file():
        raise SettingsError(f"{path}: missing; flow.kind simplefoam needs the flow shipped with the cavity template "
                            "(made by `make cavity-flow`)")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
