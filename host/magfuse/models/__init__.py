"""Position models behind one interface: `fit(X, Y) -> self`, `predict(X) -> (N, 2)` metres, `name`, `params()`.

    from magfuse.models.mlp import LMMLP, sweep         # the paper's MLP (Levenberg-Marquardt) and its sweep
    from magfuse.models.cells import CellMLP            # magfuse's MLP with a softmax over floor cells
    from magfuse.models.ensemble import best_k          # the sweep's best networks merged into one
    from magfuse.models.baselines import make_baseline  # the methods it is compared with

X is (N, F), already min-max scaled to [-1, 1] by the caller; Y is (N, 2) positions in metres. Importing this
package loads nothing heavy; each model module imports its own dependencies.
"""
