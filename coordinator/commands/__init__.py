"""One module per `tlswarm` subcommand, each exposing `register(subparsers)`; found by the CLI."""
