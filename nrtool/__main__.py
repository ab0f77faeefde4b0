"""``python -m nrtool`` → the CLI."""

from nrtool.cli import main

main()
