"""Files the way their tools write them: OpenFOAM dictionaries and fields, CF-netCDF currents,
OpenDrift/Leeway trajectory files."""

from ergosearch.domain.terms import CaseFileError
from ergosearch.io.cfcurrents import CurrentGrid, read_currents
from ergosearch.io.foamio import read_dict, read_field, write_dict, write_field
from ergosearch.io.opendrift import DriftParticles, read_particles

__all__ = ["CaseFileError", "read_dict", "read_field", "write_dict", "write_field", "CurrentGrid", "read_currents",
           "DriftParticles", "read_particles"]
