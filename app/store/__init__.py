"""Persistence of col: runs, episodes, steps, checkpoints, metrics, users, tokens and labels
(see docs/architecture.md)."""

from app.store.repo import LABEL_SOURCES, LABELS, ROLES, StepRecord, Store, StoreError, default_url, hash_token

__all__ = ["LABELS", "LABEL_SOURCES", "ROLES", "StepRecord", "Store", "StoreError", "default_url", "hash_token"]
