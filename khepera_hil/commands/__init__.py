"""One module per ``khepera-hil`` subcommand; each defines ``register(subparsers)``.

Modules whose names start with ``_`` are shared helpers, not commands: ``_argtypes`` (option
types) and ``_options`` (the robot, recording and steering options, turned into configs in
one place). No command imports another.
"""
