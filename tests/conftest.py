"""Shared fixtures: cases made by the CLI's own builder, and real OpenFOAM."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

# OpenBLAS picks its kernels by the processor unless told: another kernel sums a dot product in
# another order, and the golden tables (tests/data/golden, made with this one) differ in last digits.
# Set before numpy is first imported, here and in the CLI processes the tests start.
os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")

import pytest

from ergosearch.runtime import configure

configure()  # the process set-up of the entry points (BLAS threads), as the CLI has it
from ergosearch.case.builder import build_case
from ergosearch.case.openfoam import BASHRC as OPENFOAM_BASHRC

SMALL_CAVITY = ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05"]


def ensure_openfoam() -> Path:
    """Debian's OpenFOAM, installed with apt-get where it is missing (the tests need the real one)."""
    if not OPENFOAM_BASHRC.is_file():
        if shutil.which("apt-get") is None or os.geteuid() != 0:
            pytest.fail("OpenFOAM (Debian package openfoam) is missing and cannot be installed here: "
                        "run `make openfoam` as root")
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
        subprocess.run(["apt-get", "install", "-y", "-qq", "openfoam"], check=True, env=env,
                       stdout=subprocess.DEVNULL)
    return OPENFOAM_BASHRC


@pytest.fixture(scope="session")
def openfoam() -> Path:
    return ensure_openfoam()


@pytest.fixture(scope="session")
def cases_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cases")


@pytest.fixture(scope="session")
def cavity_case(cases_root) -> Path:
    """The cavity template at its default (paper) size."""
    return build_case("cavity", cases_root / "cavity").path


@pytest.fixture(scope="session")
def unije_case(cases_root) -> Path:
    """The unije template at its default (paper) size."""
    return build_case("unije", cases_root / "unije").path


@pytest.fixture()
def small_cavity(tmp_path) -> Path:
    """A coarse cavity case (2500 cells), fresh for each test."""
    return build_case("cavity", tmp_path / "small", SMALL_CAVITY).path
