"""Subcommands of the ``irujax`` CLI, one module each (see ``irujax.cli.COMMANDS``)."""
