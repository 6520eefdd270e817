"""The job request's old home, kept while imports move: the models are :mod:`shadowgt.request`.

Every name this module held is re-exported from there unchanged (the same
objects), so ``from shadowgt.models import JobRequest`` keeps working. New code
imports from :mod:`shadowgt.request`.
"""

from shadowgt.request import *  # noqa: F401,F403
from shadowgt.request import __all__  # noqa: F401
