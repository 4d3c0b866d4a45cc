"""Persistence of col: runs, episodes, steps, checkpoints and metrics (see docs/architecture.md)."""

from app.store.repo import StepRecord, Store, StoreError

__all__ = ["StepRecord", "Store", "StoreError"]
