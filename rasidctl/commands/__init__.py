"""One module per ``rasidctl`` subcommand: ``add_parser`` and ``run``."""
