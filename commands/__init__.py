"""The command line's commands, one module per command group (cli.py assembles the app)."""
