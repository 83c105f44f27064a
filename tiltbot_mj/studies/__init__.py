"""Studies built on rollouts: cross-validation of the engines (``validate``), Floquet analysis
(``analyze``), parameter tuning (``tune``), sweeps (``sweep``) and benchmarks (``bench``).

Each module is a library first; its ``add_arguments(parser)`` and ``run(args) -> int`` are what
the command line (:mod:`tiltbot_mj.apps.cli`) calls. No module here imports the command line.
"""
