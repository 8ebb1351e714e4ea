"""``python -m nmc`` runs the command-line interface."""

from nmc.cli import main

raise SystemExit(main())
