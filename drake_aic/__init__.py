"""drake-aic: the active inference controller of Baioumy et al. (ICRA 2021) as Drake systems.

``drake_aic.AicController`` is the controller as one Drake system
(:mod:`drake_aic.aic.aic_controller`), built from ``drake_aic.AicParams`` and
``drake_aic.LearningParams`` (:mod:`drake_aic.aic.params`).
"""

_PUBLIC = {
    "AicController": "drake_aic.aic.aic_controller",
    "AicParams": "drake_aic.aic.params",
    "LearningParams": "drake_aic.aic.params",
}
__all__ = list(_PUBLIC)


def __getattr__(name):  # imported on first use: ``import drake_aic`` stays light (no pydrake)
    if name in _PUBLIC:
        import importlib

        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'drake_aic' has no attribute '{name}'")
