"""Project-wide defaults, in one place.

``DEFAULT_PIPELINE`` is the pipeline that ``cp4d`` builds when neither ``--pipeline``
nor ``$CP4D_PIPELINE`` names one. Switch it here when the real pipeline lands.
"""

from __future__ import annotations

DEFAULT_PIPELINE = "nodes.examples:PIPELINE"

# The store used when neither --store nor $CP4D_STORE is given (relative to the cwd).
DEFAULT_STORE = ".cp4d/store"
STORE_ENV = "CP4D_STORE"
