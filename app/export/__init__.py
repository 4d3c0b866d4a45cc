"""Data out of the store and back in (docs/data.md): Minari datasets (``minari.py``), LeRobotDataset
v3 (``lerobot.py``), CSV / parquet tables (``tables.py``), all read through ``source.py``; a
Minari dataset into the store as a run of demonstrations (``importer.py``)."""
