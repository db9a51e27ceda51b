"""The ``layoutmvs`` command (:mod:`~layoutmvs.cli.main`): one module per subcommand, each with ``register``.

Exit codes and error handling are defined once in :mod:`layoutmvs.cli.main`. Imports: anything;
nothing outside this package imports it.
"""
