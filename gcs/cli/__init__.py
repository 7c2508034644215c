"""The ``delaygcs`` command line: one module per subcommand, dispatched by :mod:`gcs.cli.main`."""
