"""ReFit extension entry point: the add-on itself lives in the ``refit_addon`` package."""

from .refit_addon import register, unregister

__all__ = ["register", "unregister"]
