"""``copa experiment tune``: per-method Optuna studies on the paper's composite loss.

``loss`` (the composite loss), ``space`` (what each method tunes, and the ranges), ``study`` (the
ask/tell loop on the executor), ``report`` (best.yaml, trials.csv, convergence.png, report.md),
``command`` (the CLI).
"""
