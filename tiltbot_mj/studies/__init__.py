"""Studies built on rollouts: cross-validation of the engines (``validate``), Floquet analysis
(``analyze``), parameter tuning (``tune``), sweeps (``sweep``), success rates over a family of
variants (``robustness``) and benchmarks (``bench``).

Each module is a library first; its ``add_arguments(parser)`` and ``main(args) -> int`` are what
the command line (:mod:`tiltbot_mj.apps.cli`) calls. No module here imports the command line.
"""
