"""The paper's kinematic + dynamic model (eqs. 2-6, 40) as numpy values and CasADi symbols."""

from offboard.model.forms import coriolis_C, inertia_M, kinematics_J, kinematics_J_dpsi, regressor_Y
from offboard.model.plant import DisturbedPlant

__all__ = ["kinematics_J", "kinematics_J_dpsi", "inertia_M", "coriolis_C", "regressor_Y", "DisturbedPlant"]
