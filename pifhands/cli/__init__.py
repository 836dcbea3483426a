"""The `pifhands` command line: one thin module per subcommand (parse, call the library, print).

`pifhands.cli.main:main` is the entry point; each subcommand module has `register(subparsers)`.
"""
