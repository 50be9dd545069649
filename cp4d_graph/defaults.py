"""Project-wide defaults, in one place.

``DEFAULT_PIPELINE`` is the pipeline that ``cp4d`` builds when neither ``--pipeline``
nor ``$CP4D_PIPELINE`` names one: the scene pipeline of issue 7 (lift -> simulate ->
compose -> render -> metrics). The engine's example pipeline is ``nodes.examples:PIPELINE``.
"""

from __future__ import annotations

DEFAULT_PIPELINE = "nodes.pipeline:PIPELINE"

# The store used when neither --store nor $CP4D_STORE is given (relative to the cwd).
DEFAULT_STORE = ".cp4d/store"
STORE_ENV = "CP4D_STORE"
