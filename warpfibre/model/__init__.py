"""Model: the beam element options, DOF map and the network model built from geometry."""

from .beam import ELEMENTS, BeamOptions
from .dofs import BOUNDARIES, JOINTS, DofMap, build_dofs
from .network_model import NetworkModel, build_model

__all__ = ["ELEMENTS", "BOUNDARIES", "JOINTS", "BeamOptions", "DofMap", "build_dofs", "NetworkModel", "build_model"]
