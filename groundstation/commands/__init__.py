"""One module per sub-command; each exposes ``register(subparsers)`` and sets ``func=run``.

``run(args) -> int`` returns the exit code. The CLI discovers the modules here, so a new command is
a new file and nothing else.
"""
