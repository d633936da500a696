"""``python -m kinlab`` is the ``kinlab`` command."""

from .cli import main

raise SystemExit(main())
