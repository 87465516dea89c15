"""Training, benchmarking and the ``agv`` command line, one module per verb: ``agv tune``
(:mod:`train.tune`), ``agv train`` (:mod:`train.learn`), ``agv bench`` (:mod:`train.bench`),
``agv reproduce`` (:mod:`train.reproduce`), ``agv play`` (:mod:`train.play`), ``agv export`` and
``agv kernels``; what they share: the controller registry (:mod:`train.registry`), statistics
(:mod:`train.stats`), report writing (:mod:`train.report`), plots (:mod:`train.plots`), the
output-folder policy (:mod:`train.outputs`), checkpoints (:mod:`train.checkpoints`) and trained
policies as predictors (:mod:`train.trained`)."""

from train.trained import load_default_policies, load_default_policy, load_policy

__all__ = ["load_default_policies", "load_default_policy", "load_policy"]
