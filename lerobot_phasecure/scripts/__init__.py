"""Command-line entry points, one module per `phasecure` subcommand."""
