"""One module per ``cutin-acc`` sub-command: ``add_parser(subparsers)`` and ``run(args)``."""
