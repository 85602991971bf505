"""The old name of :mod:`torchsgfp.safety.certificate`, kept importable (the API reference documented it)."""
from .safety.certificate import *  # noqa: F401,F403
from .safety.certificate import __all__  # noqa: F401
