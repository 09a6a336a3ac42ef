"""The ``pqlf`` command: one front door to training, export, firmware, the bench and the evaluation.

``pqlf train|export|firmware|run|hil|robot|bench|paper|controller …`` runs the same code as the
``python -m …`` forms (``pqlf --help`` lists them). ``__version__`` is the installed distribution's.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pqlf")
except PackageNotFoundError:  # run from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
