"""One module per ``khepera-hil`` subcommand; each defines ``register(subparsers)``."""
