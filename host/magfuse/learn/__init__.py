"""Learning: position models behind one interface, their one registry, the evaluation splits and the bundle.

    from magfuse.learn.methods import make, fit, names     # every method by name (MLPs and baselines)
    from magfuse.learn.lm import LMMLP                       # the paper's MLP (Levenberg-Marquardt)
    from magfuse.learn.sweep import sweep                    # its hidden sizes x restarts, chosen by validation
    from magfuse.learn.cells import CellMLP                  # magfuse's MLP with a softmax over floor cells
    from magfuse.learn.ensemble import best_k                # the sweep's best networks merged into one
    from magfuse.learn.neighbours import WKNN                # a baseline (one module per family, below)
    from magfuse.learn.splits import make_splits             # train/test splits that never share a location
    from magfuse.learn.bundle import load_bundle             # the model.json a trained model is written as

The interface (magfuse.learn.registry.PositionModel): `fit(X, Y) -> self`, `predict(X) -> (N, 2)` metres,
`name`, `params()`. X is (N, F), already min-max scaled to [-1, 1] by the caller; Y is (N, 2) positions in
metres.

The modules, one job each:
  registry                the interface, Context, register/make/fit: the one registry of methods
  methods                 the complete catalogue: imports every module that registers methods
  mlp_methods             the MLP methods (mlp-lm, -lm-ens, -lbfgs, -adam, -cells, -auto) as registry entries
  network                 the tanh hidden layer and weight layout every MLP shares
  mlp, lm, sklearn_mlp    the paper's two-output MLP: network and format; its LM trainer; its sklearn trainers
  sweep, ensemble         the paper's model selection; the best networks merged into one
  cells                   magfuse's MLP with a softmax over floor cells
  baseline                what every baseline shares, and register_baseline
  neighbours, trees, kernels, elm, radiomap, wqs, bayes   the baselines, one module per family (docs/baselines.md)
  dataset, splits, metrics, budget, bundle         the survey, the splits, the errors, the board's heap, model.json

Importing this package imports nothing (so `magfuse --help` and the survey verbs do not load scikit-learn);
importing magfuse.learn.methods imports every module that registers methods, so its make/fit/names see them
all. Those modules import the registry, the registry none of them (no import cycle).
"""
