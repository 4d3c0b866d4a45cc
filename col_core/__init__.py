"""col_core: the learning library of col (environments, pilots, algorithms, benchmarks).

Importing it registers the ``col/...`` gymnasium environments.
"""

from col_core import envs as envs  # noqa: F401  (registers the environments)

__version__ = "0.1.0"
