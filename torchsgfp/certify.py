"""Kept importable for the API reference's old name: the module is :mod:`torchsgfp.safety.certificate`."""
from .safety.certificate import *  # noqa: F401,F403
from .safety.certificate import __all__  # noqa: F401
