"""Learners for the MAACC-RL controllers (SPEC §4.1–4.3): pure NumPy/SciPy, no MuJoCo.

Sign conventions: continuous time ``u = −K e`` (K = R⁻¹BᵀP, policy iteration / CARE);
discrete time ``u = L e`` (L = −(R + BᵀPB)⁻¹BᵀPA, HDP / DARE).
"""
from __future__ import annotations

from .error_model import (
    LearningError,
    care_reference,
    consistent_model,
    dare_reference,
    discretize,
    is_stabilizable,
    thesis_model,
)
from .excitation import Excitation
from .hdp import HDPResult, P_from_critic, hdp, hdp_basis, sample_states
from .pi import (
    PIData,
    PIResult,
    P_from_phat,
    collect_model_data,
    data_from_displacement,
    data_from_trajectory,
    kleinman,
    policy_iteration,
    quad_basis,
)

__all__ = [
    "LearningError", "care_reference", "consistent_model", "dare_reference", "discretize",
    "is_stabilizable", "thesis_model", "Excitation", "HDPResult", "P_from_critic", "hdp",
    "hdp_basis", "sample_states", "PIData", "PIResult", "P_from_phat", "collect_model_data",
    "data_from_trajectory", "data_from_displacement", "kleinman", "policy_iteration", "quad_basis",
]
