"""safedoa: safe domains of attraction for discrete-time systems, learned and verified.

The executable companion of "Safe Domains of Attraction for Discrete-Time Nonlinear Systems:
Characterization and Verifiable Neural Network Estimation". The names a user needs are here;
each lives in the module of its stage, where there is more:

- `System`, `load_system` (`safedoa.systems`): x+ = f(x), its safe set and box (Section III, X);
- `ValueFunctions`, `safe_doa_grid` (`safedoa.values`): V, W and the true safe DOA (V to VII);
- `train`, `settings_for` (`safedoa.learner`): the Zubov learner (Section IX);
- `certify` (`safedoa.pipeline`): the quadratic, neural and Lyapunov certificates and the
  growth (Section X and ours; their conditions in `safedoa.certificate`);
- `write_certificate` (`safedoa.certfile`): CERT.json with its statement (`Statement`,
  `safedoa.statement`: what it proves, as data), its leaves and its model;
- `Growth` (`safedoa.grow`), `Budget` (`safedoa.verify`): the settings of growth and search;
- `check` (`safedoa.check.check_certificate`): the independent re-validation;
- `load_region` (`safedoa.region`), `monte_carlo` (`safedoa.montecarlo`): the certified
  region as a set, and its share of the true safe DOA;
- `plot` (`safedoa.plots.certificate_figure`): the paper-style figure;
- `Cache` (`safedoa.cache`): where computed results are kept, keyed by their inputs.

Each is imported on first use, so that `import safedoa` (and the command line's --help)
imports neither torch nor sympy. Importing it first fixes the CPU kernels of torch, MKL,
numpy and OpenBLAS (`safedoa.kernels`), so that every machine prints the same numbers.
"""
from .kernels import pin as _pin

_pin()

__version__ = "0.1.0"

_LAZY = {"System": ("systems", "System"), "InvalidSystem": ("systems", "InvalidSystem"),
         "REGISTRY": ("systems", "REGISTRY"), "load_system": ("systems", "load_system"),
         "ValueFunctions": ("values", "ValueFunctions"), "lyapunov_matrix": ("values", "lyapunov_matrix"),
         "safe_doa_grid": ("values", "safe_doa_grid"), "value_iteration": ("values", "value_iteration"),
         "train": ("learner", "train"), "settings_for": ("learner", "settings_for"),
         "certify": ("pipeline", "certify"), "write_certificate": ("certfile", "write_certificate"),
         "Statement": ("statement", "Statement"),
         "Growth": ("grow", "Growth"), "Budget": ("verify", "Budget"),
         "check": ("check", "check_certificate"), "load_region": ("region", "load_region"),
         "monte_carlo": ("montecarlo", "monte_carlo"), "plot": ("plots", "certificate_figure"),
         "Cache": ("cache", "Cache")}

__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'safedoa' has no attribute {name!r}")
