"""The physics of a search, in SI units: the flow (fluxes, currents, Stokes) and its sampler, the
transport of m (finite volumes: weno5, linear upwind; or particles) behind one face
(`ProbabilityField`), its mass budget, the HEDAC potential and the sensing."""

from ergosearch.physics.budget import MassBudget
from ergosearch.physics.particles import ParticleField
from ergosearch.physics.potential import Potential
from ergosearch.physics.probability import GridField, ProbabilityField
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.sensing import Sensing, point_exposure
from ergosearch.physics.transport import Transport

__all__ = ["MassBudget", "Transport", "ParticleField", "GridField", "ProbabilityField", "FlowSampler", "Potential",
           "Sensing", "point_exposure"]
