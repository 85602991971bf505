"""The old name of :mod:`torchsgfp.safety.witness`, kept importable (the API reference documented it)."""
from .safety.witness import *  # noqa: F401,F403
from .safety.witness import __all__  # noqa: F401
