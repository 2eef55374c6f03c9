"""``python -m rpdstore`` runs the CLI."""

from rpdstore.cli import main

main()
