"""``python -m rpdstore`` runs the CLI."""

from rpdstore.cli import main

if __name__ == "__main__":  # also keeps a spawned reader process from running the CLI
    main()
