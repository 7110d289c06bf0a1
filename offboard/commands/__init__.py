"""Subcommands of `offboard`; each module has register(subparsers)."""
