"""The complete catalogue of methods: importing this module registers every one, then looks them up.

    from magfuse.learn.methods import make, fit, names

Each module below registers its methods in magfuse.learn.registry when it is imported; the order of these
imports is the registry's order: the MLPs, then the baselines (docs/baselines.md). The lookups are the
registry's own, imported from here so that whoever calls them has every method registered. Importing it
loads scikit-learn, so the verbs import it when they run, not when the command starts.
"""

from magfuse.learn import mlp_methods, neighbours, trees, kernels, elm, radiomap, wqs, bayes  # noqa: F401, I001
from magfuse.learn.registry import METHODS, fit, make, names

__all__ = ["METHODS", "fit", "make", "names"]
