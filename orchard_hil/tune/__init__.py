"""``orchard-hil tune``: an Optuna study of the controller's gains on the chassis model.

- :mod:`~orchard_hil.tune.config`: the ``[tune]`` table (runs, conditions, weights, pruning);
- :mod:`~orchard_hil.tune.space`: ``[tune.space]``, the controller keys searched and their ranges;
- :mod:`~orchard_hil.tune.evaluate`: one trial's runs through :mod:`orchard_hil.twin` (the live tick
  against the emulator's world on a simulated clock);
- :mod:`~orchard_hil.tune.score`: the figures of a run and the objective (pure);
- :mod:`~orchard_hil.tune.study`: samplers, pruner, storage, local and Ray workers;
- :mod:`~orchard_hil.tune.output`: the tuned config file and the report.

Offline only, like the twin: it imports the emulator; ``orchard-hil run`` never imports this package.
"""
