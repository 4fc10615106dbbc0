# SPDX-License-Identifier: GPL-3.0-or-later
"""The scalar bilinear forms shared by the FEM solvers (scikit-fem): Laplacian and mass."""

from __future__ import annotations

from skfem import BilinearForm
from skfem.helpers import dot, grad

__all__ = ["laplace", "mass"]


@BilinearForm
def laplace(u, v, w):
    """(grad u, grad v): the stiffness form."""
    return dot(grad(u), grad(v))


@BilinearForm
def mass(u, v, w):
    """(u, v): the mass form."""
    return u * v
