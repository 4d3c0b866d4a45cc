# Shared pytest configuration for col's tests. Run the suite as `python -m pytest` from the
# repository root, which puts the root on sys.path so that `col_core` imports uninstalled.
