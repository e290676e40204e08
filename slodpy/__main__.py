"""``python -m slodpy`` runs the command-line interface."""

from slodpy.cli import main

raise SystemExit(main())
