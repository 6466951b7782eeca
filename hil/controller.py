"""The hybrid controller's public names, kept here for the modules that import them from
``hybrid_hil.hil.controller``; the code is in hil/control/ (law.py: eqs 12-16; stages.py: the
additions; preset_files/*.yaml)."""
from hybrid_hil.hil.control import *  # noqa: F401,F403
from hybrid_hil.hil.control import __all__  # noqa: F401
