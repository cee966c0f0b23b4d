"""safedoa: safe domains of attraction for discrete-time systems, learned and verified.

The executable companion of "Safe Domains of Attraction for Discrete-Time Nonlinear Systems:
Characterization and Verifiable Neural Network Estimation". The library is a folder per
stage of the pipeline, and a module imports only from its own stage and those before it
(tests/test_lint.py holds that):

| stage          | what it holds                                                               |
|----------------|-----------------------------------------------------------------------------|
| `base`         | pinned CPU kernels, threads, rounding bounds, default counts, files         |
| `problem`      | symbolic maps, systems (Section III), statements, the file's schema         |
| `truth`        | value functions, true safe DOA (V to VII), robust and controlled references |
| `enclosures`   | interval, affine, second-order and reachable-set bounds; W_N and CROWN      |
| `check`        | the independent checker, written again from the engine                      |
| `search`       | branch and bound, level searches, their Dask form and the cluster           |
| `certificates` | quadratic, neural, Lyapunov, controlled certificates; growth; pipeline      |
| `learning`     | the Zubov learner (Section IX), guided by the certified level               |
| `exports`      | alpha-beta-CROWN, dReal and SMT2 files and the tools that read them         |
| `reports`      | the book's tables, figures, Monte Carlo shares, sweeps and cache            |
| `cli`          | the command line                                                            |

The names a user needs are here; each lives in the module of its stage, where there is more:

- `System`, `load_system` (`safedoa.problem.systems`): x+ = f(x), its safe set and box
  (Section III, X);
- `ValueFunctions`, `safe_doa_grid` (`safedoa.truth.values`): V, W and the true safe DOA
  (V to VII);
- `train`, `settings_for` (`safedoa.learning.learner`): the Zubov learner (Section IX);
- `certify` (`safedoa.certificates.pipeline`): the quadratic, neural and Lyapunov
  certificates and the growth (Section X and ours; their conditions in
  `safedoa.certificates.certificate`);
- `write_certificate` (`safedoa.certificates.certfile`): CERT.json with its statement
  (`Statement`, `safedoa.problem.statement`: what it proves, as data), its leaves and model;
- `Growth` (`safedoa.certificates.grow`), `Budget` (`safedoa.search.verify`): the settings of
  growth and search;
- `check` (`safedoa.check.check_certificate`): the independent re-validation;
- `load_region` (`safedoa.certificates.region`), `monte_carlo` (`safedoa.reports.montecarlo`):
  the certified region as a set, and its share of the true safe DOA;
- `plot` (`safedoa.reports.plots.certificate_figure`): the paper-style figure;
- `Cache` (`safedoa.reports.cache`): where computed results are kept, keyed by their inputs;
- `Controller` (`safedoa.certificates.control`): the feedback of a certificate of a system with
  inputs (the book's chapter 11), NaN outside its certified region.

Each is imported on first use, so that `import safedoa` (and the command line's --help)
imports neither torch nor sympy. Importing it first fixes the CPU kernels of torch, MKL,
numpy and OpenBLAS (`safedoa.base.kernels`), so that every machine prints the same numbers.
"""
from .base.kernels import pin as _pin

_pin()

__version__ = "0.1.0"

_LAZY = {"System": ("problem.systems", "System"), "InvalidSystem": ("problem.systems", "InvalidSystem"),
         "REGISTRY": ("problem.systems", "REGISTRY"), "load_system": ("problem.systems", "load_system"),
         "ValueFunctions": ("truth.values", "ValueFunctions"), "lyapunov_matrix": ("truth.values", "lyapunov_matrix"),
         "safe_doa_grid": ("truth.values", "safe_doa_grid"), "value_iteration": ("truth.values", "value_iteration"),
         "train": ("learning.learner", "train"), "settings_for": ("learning.learner", "settings_for"),
         "certify": ("certificates.pipeline", "certify"), "write_certificate": ("certificates.certfile", "write_certificate"),
         "Statement": ("problem.statement", "Statement"),
         "Growth": ("certificates.grow", "Growth"), "Budget": ("search.verify", "Budget"),
         "check": ("check", "check_certificate"), "load_region": ("certificates.region", "load_region"),
         "monte_carlo": ("reports.montecarlo", "monte_carlo"), "plot": ("reports.plots", "certificate_figure"),
         "Cache": ("reports.cache", "Cache"), "Controller": ("certificates.control", "Controller")}

__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'safedoa' has no attribute {name!r}")
