"""Learning: position models behind one interface, their registry, the evaluation splits and the bundle.

    from magfuse.learn.registry import Context, make, fit  # every method by name (MLPs and baselines)
    from magfuse.learn.mlp import LMMLP, sweep               # the paper's MLP (Levenberg-Marquardt), its sweep
    from magfuse.learn.cells import CellMLP                  # magfuse's MLP with a softmax over floor cells
    from magfuse.learn.ensemble import best_k                # the sweep's best networks merged into one
    from magfuse.learn.baselines import make_baseline        # the methods it is compared with
    from magfuse.learn.splits import make_splits             # train/test splits that never share a location
    from magfuse.learn.bundle import load_bundle             # the model.json a trained model is written as

The interface (magfuse.learn.registry.PositionModel): `fit(X, Y) -> self`, `predict(X) -> (N, 2)` metres,
`name`, `params()`. X is (N, F), already min-max scaled to [-1, 1] by the caller; Y is (N, 2) positions in
metres. Importing this package loads nothing heavy; each module imports its own dependencies.

Module graph (no cycles): network <- mlp <- ensemble; network <- cells; baselines; dataset; splits;
metrics; budget; registry (every method, built on all of the above); bundle (registry's model classes).
"""
