"""Fleet analysis: a detection cache, counterfactual policy sweeps over it, and reports on Dask.

``cache.py`` runs every frame through every tier once; ``sweep.py`` runs the real
controller over the cache for many configurations; ``distributed.py`` spreads
report files and sweep points over a Dask cluster (the optional ``fleet`` extra,
never imported by the daemon); ``scheduler.py`` checks a ``--scheduler`` spec
before any work; ``cli.py`` registers ``rams cache`` and ``rams sweep``.
"""
