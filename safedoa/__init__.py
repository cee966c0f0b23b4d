"""safedoa: safe domains of attraction for discrete-time systems, learned and verified.

The executable companion of "Safe Domains of Attraction for Discrete-Time Nonlinear Systems:
Characterization and Verifiable Neural Network Estimation". One module per stage:

- `safedoa.systems`: the system x+ = f(x), its safe set and verification box (Section III, X).
- `safedoa.values`: the value functions V, W and the ground truth they give (Sections V to VII).
"""
from .systems import REGISTRY, InvalidSystem, System, load_system
from .values import ValueFunctions, lyapunov_matrix, safe_doa_grid, value_iteration

__version__ = "0.1.0"

__all__ = ["System", "InvalidSystem", "REGISTRY", "load_system", "ValueFunctions",
           "lyapunov_matrix", "safe_doa_grid", "value_iteration", "__version__"]
