"""The old name of :mod:`torchsgfp.safety.dense`, kept importable (the API reference documented it)."""
from .safety.dense import *  # noqa: F401,F403
from .safety.dense import __all__  # noqa: F401
