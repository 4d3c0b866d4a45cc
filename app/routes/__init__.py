"""HTTP routes kept out of ``app/main.py``: one ``APIRouter`` per feature, included by ``create_app``.

``labels``: remote labeling of recorded episodes (the ``/label`` page, its queue, replays and labels).
"""
