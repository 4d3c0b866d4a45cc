"""Persistence of col: runs, episodes, steps, checkpoints, metrics, users, tokens and labels
(see docs/architecture.md); the rows it hands back are the frozen dataclasses of ``rows.py``."""

from app.store.repo import LABEL_SOURCES, LABELS, ROLES, StepRecord, Store, StoreError, default_url, hash_token
from app.store.rows import public

__all__ = ["LABELS", "LABEL_SOURCES", "ROLES", "StepRecord", "Store", "StoreError", "default_url", "hash_token",
           "public"]
