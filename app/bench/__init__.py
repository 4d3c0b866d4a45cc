"""The live benchmarks (``col bench serve|browser|browser-tls|label|cycle-live|export|attack``) and
``serverproc``, the real ``col serve`` in a subprocess they and the end-to-end tests start.

Each bench module's ``main(argv)`` parses its own arguments; ``app/cli.py``'s ``BENCHES`` is the
one place that registers them. Nothing here is imported by the server itself.
"""
